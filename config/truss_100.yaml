# A chain of 100 of the default cells (config/truss_cell.yaml): a jointed truss (a deployable mast's
# joints in a row). Socket 1 moves with the excitation (harmonic, 800 rad/s, 1.5 mm, as the cell);
# ball k is linked to socket k+1 (KL, CL), ball 100 to the ground (Ks, Cs); every joint has the cell's
# clearance (1.0 mm), contact and friction, with a 10 % lognormal scatter of the clearance between the
# joints (wear; seeded, so every run of this file has the same joints). Every parameter not named here
# takes the default of config/truss_cell.yaml (docs/parameters.md). SI units.
#   spherical-joint-sim simulate --params config/truss_100.yaml --duration 1 --out runs/truss_100.mcap
spherical_joint_sim:
  ros__parameters:
    truss:
      cells: 100
      link_stiffness: 1.0e4           # KL [N/m], as the cell's ball link Ks
      link_damping: 2.0               # CL [N s/m]
      scatter:
        clearance: 0.1                # log standard deviation of each joint's clearance factor
        seed: 7
