# The paper's robot (the seed paper's Table I; pcr_core/config.py's flat defaults, written out in the
# per-leg form of issue 19): three identical soft legs 120 deg apart, three straight tendons per leg,
# spherical joints at a rigid platform. Same physics and fingerprint as the preset 'accurate' (the
# package's default robot, the one the shipped ANN is trained for).
#   pcr render --robot config/robots/paper.yaml --out out/paper.png
# Units: SI (m, Pa, kg/m^3, N, m/s^2). Frames: base frame z up, origin at the base centre; each leg's
# body z along its unloaded centreline (+z), body x radially outward; tendon angles from body x about
# body z. Tension order: leg-major, then each leg's tendon list (leg0_t0, leg0_t1, ..., leg2_t2).
name: paper
# discretisation: all six strain modes at order 1 (the accurate preset, 12 per leg), 5 Gauss points:
# within 0.0005 mm of the converged statics (docs/model.md, "Convergence study"). The paper's own
# 3-strain basis (its Table II: order-0 bend x, bend y, elongation; 'preset: paper') is 0.047 mm off.
orders: {bend_x: 1, bend_y: 1, torsion: 1, shear_x: 1, shear_y: 1, elongation: 1}
n_gauss: 5
platform: true
platform_joint: spherical      # no moment through the leg-platform joints
tension_min: 0.0               # N, every tendon (a tendon entry may override)
tension_max: 20.0              # N
gravity: [0.0, 0.0, 0.0]       # m/s^2, base frame (off, as in the paper)
platform_mass: 0.0             # kg
legs:
  - base_angle_deg: 0          # base at base_radius (cos, sin, 0)
    base_radius: 0.1
    platform_angle_deg: 0      # attachment at platform_radius (cos, sin, 0) in the platform frame
    platform_radius: 0.1
    length: 0.3                # m, unloaded leg
    rod_radius: 0.03           # m, solid circular section
    youngs_modulus: 1.0e+6     # Pa (silicone-like)
    poisson_ratio: 0.5         # G = E / (2 (1 + nu))
    density: 1000              # kg/m^3 (acts only with gravity)
    tendons:
      - {angle_deg: 0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 120, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 240, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
  - base_angle_deg: 120
    base_radius: 0.1
    platform_angle_deg: 120
    platform_radius: 0.1
    length: 0.3
    rod_radius: 0.03
    youngs_modulus: 1.0e+6
    poisson_ratio: 0.5
    density: 1000
    tendons:
      - {angle_deg: 0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 120, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 240, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
  - base_angle_deg: 240
    base_radius: 0.1
    platform_angle_deg: 240
    platform_radius: 0.1
    length: 0.3
    rod_radius: 0.03
    youngs_modulus: 1.0e+6
    poisson_ratio: 0.5
    density: 1000
    tendons:
      - {angle_deg: 0, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 120, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
      - {angle_deg: 240, offset: 0.02, tip_offset: 0.02, helix_turns: 0.0}
