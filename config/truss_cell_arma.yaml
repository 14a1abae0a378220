# The random-excitation scene: the natural modes `spherical-joint-sim analyze` identifies.
# The paper's standard case (config/truss_cell.yaml: every parameter not set here has its value) with
# a dynamic socket (m1 = 0.1 kg on K1 = 1e4 N/m to a moving base) and ARMA base excitation instead of
# the 800 rad/s sine: a sine drives a periodic response whose poles are the forcing's lines, a
# broadband drive excites the modes. The ARMA series (excitation.arma_*, its band around 660 rad/s at
# excitation.arma_rate 1 kHz, sigma 0.3 mm) makes ~220 contacts per second at clearance 1 mm (in contact
# ~20 % of the time); node.rate 10 kHz resolves a contact (~1 ms) by ~8 samples.
# Record 10 s (1e5 samples, ~48 MB of MCAP):
#   spherical-joint-sim simulate --params config/truss_cell_arma.yaml --duration 10 --out arma.mcap
#   spherical-joint-sim analyze arma.mcap
# finds the first mode at ~359 rad/s (zeta ~0.037), between the paper's bounds sqrt(Ks/(m+m1)) = 258.2
# and sqrt(Ks/m) = 447.2 rad/s (Fig. 8): ball and socket moving together on both links, near
# sqrt((Ks+K1)/(m+m1)) = 365.1 rad/s (test/test_identification.py checks it).
spherical_joint_sim:
  ros__parameters:
    socket:
      mode: dynamic                   # prescribed | dynamic
    excitation:
      source: arma                    # harmonic | arma | topic | none
      arma_sigma: 3.0e-4              # [m]
      arma_rate: 1000.0               # [Hz] the ARMA series' own rate (its band stays at ~660 rad/s)
    node:
      rate: 10000.0                   # [Hz]
