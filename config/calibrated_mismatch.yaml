# The robot calibrated on the simulated mismatched plant (config/plant_mismatch.yaml) by the workflow of
# docs/calibration.md: `pcr calibrate fit` of a ROS recording (scripts/calibration_run.py record, 160
# random targets, tension_max 19 N, 0.05 mm noise on platform_position), starting robot `preset:
# accurate` with gravity on. Its lines below are the fit's own figures. The calibrator never saw the
# plant file. Used by docs/calibration.md ("Evaluate", "Retrain the ANN") and scripts/calibration_demo.sh.
# calibrated by pcr calibrate fit, 2026-12-17 15:34 UTC
# recordings: one ROS bag of the plan (scripts/calibration_run.py record)
# samples: 147 used (118 fitted, 29 held out by time), 14538 dropped {'unpaired': 80, 'not_settled': 6320, 'dwell_repeats': 8138}
# pose rows: position + orientation; loss huber; residual scale 0.04823 mm (orientation 0.0002298 mm at the rim); fit 17.8 s
# fit RMS 3D position error: 2.67526 mm -> 0.0947924 mm
# held-out RMS 3D position error: 2.7357 mm -> 0.101611 mm
# parameter: start -> written (standard error)
#   youngs_modulus: 1e+06 Pa -> 1.20002e+06 Pa (89.419 Pa)
#   tension_bias[0]: 0 N -> 0.49591 N (0.0120632 N)
#   tension_bias[1]: 0 N -> -0.00172011 N (0.0120788 N)
#   tension_bias[2]: 0 N -> -0.00214738 N (0.0121113 N)
#   tension_bias[3]: 0 N -> -0.00416121 N (0.0121083 N)
#   tension_bias[4]: 0 N -> 0.497944 N (0.0120967 N)
#   tension_bias[5]: 0 N -> -0.00172532 N (0.0120706 N)
#   tension_bias[6]: 0 N -> -0.00264147 N (0.0120544 N)
#   tension_bias[7]: 0 N -> -0.00270542 N (0.0120933 N)
#   tension_bias[8]: 0 N -> -0.00260519 N (0.0120922 N)
#   platform_mass: 0 kg -> 0.0499883 kg (0.000439158 kg)
name: calibrated_mismatch
leg_length: 0.3
rod_radius: 0.03
youngs_modulus: 1200021.5980892244
poisson_ratio: 0.5
density: 1000.0
base_radius: 0.1
platform_radius: 0.1
leg_angles_deg: [0.0, 120.0, 240.0]
tendon_offset: 0.02
tendon_angles_deg: [0.0, 120.0, 240.0]
tension_min: 0.0
tension_max: 20.0
gravity: [0.0, 0.0, -9.81]
platform_mass: 0.04998834977848023
external_force: [0.0, 0.0, 0.0]
external_moment: [0.0, 0.0, 0.0]
orders: {bend_x: 1, bend_y: 1, torsion: 1, shear_x: 1, shear_y: 1, elongation: 1}
n_gauss: 5
legs:
- base_angle_deg: 0.0
  base_radius: 0.1
  platform_angle_deg: 0.0
  platform_radius: 0.1
  length: 0.3
  rod_radius: 0.03
  youngs_modulus: 1200021.5980892244
  poisson_ratio: 0.5
  density: 1000.0
  tendons:
  - {name: leg0_t0, angle_deg: 0.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: 0.4959096368976639, tension_gain: 1.0}
  - {name: leg0_t1, angle_deg: 120.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.0017201131771073877, tension_gain: 1.0}
  - {name: leg0_t2, angle_deg: 240.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.002147375944210628, tension_gain: 1.0}
  spacer_radius: 0.0
- base_angle_deg: 120.0
  base_radius: 0.1
  platform_angle_deg: 120.0
  platform_radius: 0.1
  length: 0.3
  rod_radius: 0.03
  youngs_modulus: 1200021.5980892244
  poisson_ratio: 0.5
  density: 1000.0
  tendons:
  - {name: leg1_t0, angle_deg: 0.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.004161205845742164, tension_gain: 1.0}
  - {name: leg1_t1, angle_deg: 120.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: 0.4979438263680469, tension_gain: 1.0}
  - {name: leg1_t2, angle_deg: 240.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.0017253154928056347, tension_gain: 1.0}
  spacer_radius: 0.0
- base_angle_deg: 240.0
  base_radius: 0.1
  platform_angle_deg: 240.0
  platform_radius: 0.1
  length: 0.3
  rod_radius: 0.03
  youngs_modulus: 1200021.5980892244
  poisson_ratio: 0.5
  density: 1000.0
  tendons:
  - {name: leg2_t0, angle_deg: 0.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.002641465796741403, tension_gain: 1.0}
  - {name: leg2_t1, angle_deg: 120.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.0027054201859445233, tension_gain: 1.0}
  - {name: leg2_t2, angle_deg: 240.0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0,
    tension_min: 0.0, tension_max: 20.0, tension_bias: -0.0026051857367028414, tension_gain: 1.0}
  spacer_radius: 0.0
