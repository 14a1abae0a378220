# The paper's standard case (Fig. 4): clearance 1.0 mm, harmonic excitation at 800 rad/s, mu = 0.1.
# A ROS 2 parameters file: `ros2 run spherical_joint_sim node --ros-args --params-file config/truss_cell.yaml`
# and `spherical-joint-sim simulate --params config/truss_cell.yaml` read the same file. SI units.
spherical_joint_sim:
  ros__parameters:
    model:
      dimension: spatial              # planar | spatial
      contact_law: kelvin_voigt_clamped  # kelvin_voigt (eq. 1 as printed) | kelvin_voigt_clamped | hunt_crossley
      friction: coulomb               # none | paper (eq. 8-12) | coulomb (dissipative, default)
    joint:
      clearance: 1.0e-3               # delta = R1 - R2 [m]
      ball_radius: 0.01               # R2 [m]
      contact_stiffness: 5.0e5        # Kp [N/m]
      contact_damping: 8.0            # Cp [N s/m]
      contact_damping_ratio: 0.0        # zeta > 0: Cp = 2 zeta sqrt(Kp m) instead (the paper's constant ratio)
      stiffness_variation: 0.0          # eps > 0: Kp (1 + eps cos k(theta - theta0)) over the contact direction
      stiffness_variation_order: 2      # k lobes
      stiffness_variation_phase: 0.0    # [rad] theta0
      contact_exponent: 1.0           # n (hunt_crossley only)
      hunt_crossley_damping: 0.0      # alpha [s/m] (hunt_crossley only)
      friction_coefficient: 0.1       # mu_c
      friction_variation: 0.0         # D of eq. 26
      friction_regularization: 1.0e-3 # slip speed of the regularised friction laws [m/s]
    ball:
      mass: 0.05                      # m [kg]
      inertia: 1.0e-3                 # I of ball + link 2 about the ball centre [kg m^2]
      link_stiffness: 1.0e4           # Ks [N/m]
      link_damping: 2.0               # Cs [N s/m]
      initial_position: [0.0, 0.0, 0.0]
      initial_velocity: [0.0, 0.0, 0.0]
      initial_angular_velocity: [0.0, 0.0, 0.0]
    socket:
      mode: prescribed                # prescribed | dynamic
      mass: 0.1                       # m1 [kg] (dynamic)
      link_stiffness: 1.0e4           # K1 [N/m] (dynamic)
      link_damping: 2.0               # C1 [N s/m] (dynamic)
      angular_velocity: [0.0, 0.0, 50.0]  # constant socket spin [rad/s]: the relative spin friction needs
    excitation:
      source: harmonic                # harmonic | arma | topic | none
      amplitude: 1.5e-3               # A [m]
      frequency: 800.0                # w [rad/s]
      direction: [0.8, 0.0, 0.6]      # unit vector
      arma_ar: [1.5, -0.9]
      arma_ma: [0.3]
      arma_sigma: 1.0e-4              # [m]
      arma_rate: 0.0                  # [Hz] the ARMA series' own rate; 0 = node.rate
      seed: 1
    truss:                            # a chain of N joints (1: the cell); see the README's truss section
      cells: 1                        # N: base -(K1,C1)- socket 1, ball k -(KL,CL)- socket k+1, ball N -(Ks,Cs)- ground
      link_stiffness: 1.0e4           # KL [N/m]
      link_damping: 2.0               # CL [N s/m]
      joints:                         # per joint k (N values, joint 1 first); [] = every joint takes joint.*
        clearance: []
        contact_stiffness: []
        contact_damping: []
        friction_coefficient: []
      scatter:                        # wear and ageing: each joint's value x a lognormal factor (log std, mean 1)
        clearance: 0.0
        contact_stiffness: 0.0
        contact_damping: 0.0
        friction_coefficient: 0.0
        seed: 0
    solver:
      method: dop853                  # dop853 (default: see docs/integration.md) | dopri5 | rodas4 (stiff contact) | paper_euler (eq. 24)
      time_step: 1.0e-6               # [s] paper_euler's step; first trial step of the adaptive methods
      rtol: 5.0e-9                    # adaptive methods: error per step <= atol + rtol |y| (see docs/integration.md)
      atol: 5.0e-12
      max_step: 0.0                   # [s] 0: bounded by the output interval only
    node:
      rate: 1000.0                    # [Hz]
      realtime: true
      record: ''
      input_timeout: 0.5              # [s]
      marker_rate: 10.0               # [Hz] markers for Foxglove's 3D panel / RViz (0 = off)
      qos_reliability: reliable       # reliable | best_effort (sample topics and markers)
      world_frame: ''                 # '' = 'world' under the node's namespace (e.g. cell1/world)
      socket_frame: ''                # '' = 'socket' under the node's namespace (the wrench's frame)
