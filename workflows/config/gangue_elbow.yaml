# CFD-DEM sweep that pins down the gangue elbow rig's machine functions.
# "Model no more than a scene needs": two gas velocities (the ends of the L16 range), two
# deflections (90 and 30 deg, the ends of the elbow-angle range 90-150 deg) and two size classes
# carried in every case (7-11 and 11-15 mm), i.e. 4 cases; the predictor interpolates through the
# fitted power laws in u_gas, d and deflection. Short sections (1 m + elbow + 1 m) keep each
# case small; the predictor extends them to the rig's 3 m.
rig: gangue_elbow
material: data/materials/gangue.toml
diameter_m: 0.05
bend_radius_over_D: 1.5
straight_before_m: 1.0
straight_after_m: 1.0
pressure_Pa: 801325.0          # 0.7 MPa gauge line pressure (mid-range of the L16 design), absolute
solids_mass_flow_kgps: 1.0
edges_m: [0.007, 0.011, 0.015]
mass_fractions: [0.5, 0.5]
feed_fraction: 0.2             # 20 % of the 1 kg/s feed is inserted: pp rates are scaled by solids fraction
velocities_mps: [20.0, 35.0]
deflections_deg: [90.0, 30.0]
mesh:
  cells_across: 2
  cells_radial: 1
  axial_cell_m: 0.03
  bend_cell_deg: 10.0
dem:
  duration_s: 1.2
  log_start_s: 0.3
  seed: 1
