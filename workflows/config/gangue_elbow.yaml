# CFD-DEM sweep that pins down the gangue elbow rig's machine functions.
# "Model no more than a scene needs": two gas velocities (the ends of the L16 range), two
# deflections (90 and 30 deg, the ends of the elbow-angle range 90-150 deg) and two size classes
# carried in every case (5-7 and 7-9 mm), i.e. 4 bend cases and 2 straight ones; the predictor interpolates through the
# fitted power laws in u_gas, d and deflection. Short sections (1 m + elbow + 1 m) keep each
# case small; the predictor extends them to the rig's 3 m. Between the two deflections the
# CFD-DEM is not a power law (a 60 deg bend misses by -38 to -33 % wall and -37 to -34 % pp
# collisions, bench part interpolation); gangue_elbow_3defl.yaml adds 60 deg (smooth walls), but
# calibrated worse on the published schemes (data/validation/gangue_elbow/README.md), so this
# stays the default.
rig: gangue_elbow
material: data/materials/gangue.toml
diameter_m: 0.05
# R/D 1: short-radius elbows (data/validation/gangue_elbow/README.md gives the reason). In the
# tight bend the inner cells are small: 9 mm is the largest size whose particle volume fits 3
# times into them (the unresolved-coupling rule), so the cases carry 5-9 mm.
bend_radius_over_D: 1.0
# the feed straight is as long as the straight cases' entry (straight_cases.entry_m): both give the
# entry laws (the predictor's first 1 m of a line), which depend on that length
straight_before_m: 1.0
straight_after_m: 1.0
pressure_Pa: 801325.0          # 0.7 MPa gauge line pressure (mid-range of the L16 design), absolute
solids_mass_flow_kgps: 1.0
edges_m: [0.005, 0.007, 0.009]
mass_fractions: [0.5, 0.5]
feed_fraction: 0.2             # 20 % of the 1 kg/s feed is inserted: pp rates are scaled by solids fraction
velocities_mps: [20.0, 35.0]
deflections_deg: [90.0, 30.0]
# One long straight per velocity gives the straight laws (fitting fit --developed-from-m): wall
# impacts of particles inserted as a suspension settle to a developed rate only after about 1 m
# (bench part straight_development), so the 1 m feed straights of the bend cases gave 0.7 (20 m/s)
# to a sixth (35 m/s) of the rate a long line sees. The first entry_m of each straight case and the
# bend cases' feed straights give the entry laws instead (the predictor's first entry_m of a line,
# before the first bend); the post-bend excess is counted over the developed rate.
straight_cases:
  entry_m: 1.0
  developed_m: 3.0
# The straights right after an elbow get their own particle-particle laws (fitting fit
# --post-bend-particle, segment kind post_bend): there the CFD-DEM pp rate is 2-10 times the upstream
# one. With developed straight laws the default: the two together calibrate best on the published
# schemes (data/validation/gangue_elbow/README.md, "Straight laws").
post_bend_particle: true
mesh:
  cells_across: 2
  cells_radial: 1
  core_fraction: 0.7
  # 5-9 mm particles in a 50 mm pipe need cells of >= 3 particle volumes (unresolved coupling),
  # so the first cell centre sits at y/R ~ 0.15, y+ ~ 2500-5000 at 0.7 MPa and 20-35 m/s. That is still inside the
  # logarithmic layer (y/R < 0.2), where Spalding's wall function holds; the default limit of
  # 300 would make every case of this rig impossible. Stated in the fitted file's provenance.
  y_plus_max: 6000.0
  axial_cell_m: 0.06
  bend_cell_deg: 15.0
dem:
  duration_s: 1.2
  log_start_s: 0.3
  seed: 1
  extra:
    # Virtual-wall roughness (Sommerfeld & Huber 1999): at every wall impact the wall is tilted by
    # N(0, S0 + K alpha_in) angles, alpha_in the incidence angle. It stands for the shape of the
    # irregular gangue (sphericity 0.85) that the DEM's spheres lack, and both parts are MEASURED on
    # LIGGGHTS multisphere clumps of that sphericity with the cases' contact law, not chosen on the
    # schemes (rig README, "Wall roughness"):
    # - K = 0.457 from single impacts at 1-24 deg (python -m workflows.shape_roughness,
    #   bench/results/shape_roughness.json; elongated 0.41, flattened 0.50);
    # - S0 = 1.71 deg from grazing travel along a floor under gravity, where spun clumps keep striking
    #   the wall on their corners and spheres with K alone slide (python -m workflows.shape_travel,
    #   bench/results/shape_travel.json; elongated 1.23, flattened 2.18 deg).
    # (The earlier 4 deg constant was chosen on the 12 schemes: a defect, replaced.)
    wall_roughness_deg: 1.71
    wall_roughness_relative: 0.457
gas:
  # coarse unresolved meshes: the U residual stalls near 1e-2 (oscillating cross-flow); stop on a stationary pressure drop (p, U residuals < 0.1)
  residual_p: 1.0e-2
  max_iterations: 2000
