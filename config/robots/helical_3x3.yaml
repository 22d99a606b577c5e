# The paper's robot with helically routed tendons: every tendon winds half a turn about its leg
# (psi(s) = psi0 + 2 pi 0.5 s / L, counter-clockwise about body z going up), so a pull bends the leg
# and also twists it; the three legs together still reach around the rest pose in every direction.
# The tendon keeps its 20 mm radius (< 30 mm rod radius) along the whole leg.
#   pcr render --robot config/robots/helical_3x3.yaml --out out/helical_3x3.png
# Units SI; frames and tension order as in paper.yaml.
name: helical_3x3
platform: true
platform_joint: spherical
# discretisation: all six strain modes at order 2 (18 per leg), 5 Gauss points: within 0.006 mm
# of the converged statics (docs/model.md, "Convergence of routed tendons"); order 1 (the accurate
# preset) is 0.10 mm off for helical tendons
orders: {bend_x: 2, bend_y: 2, torsion: 2, shear_x: 2, shear_y: 2, elongation: 2}
n_gauss: 5
leg_length: 0.3                # m
rod_radius: 0.03               # m
youngs_modulus: 1.0e+6         # Pa
poisson_ratio: 0.5
density: 1000                  # kg/m^3
base_radius: 0.1               # m
platform_radius: 0.1           # m
tension_min: 0.0               # N
tension_max: 20.0              # N
legs:                          # at 0, 120, 240 deg (the default 360 i / 3)
  - tendons:
      - {angle_deg: 0, offset: 0.02, helix_turns: 0.5}     # tip_offset defaults to offset
      - {angle_deg: 120, offset: 0.02, helix_turns: 0.5}
      - {angle_deg: 240, offset: 0.02, helix_turns: 0.5}
  - tendons:
      - {angle_deg: 0, offset: 0.02, helix_turns: 0.5}     # tip_offset defaults to offset
      - {angle_deg: 120, offset: 0.02, helix_turns: 0.5}
      - {angle_deg: 240, offset: 0.02, helix_turns: 0.5}
  - tendons:
      - {angle_deg: 0, offset: 0.02, helix_turns: 0.5}     # tip_offset defaults to offset
      - {angle_deg: 120, offset: 0.02, helix_turns: 0.5}
      - {angle_deg: 240, offset: 0.02, helix_turns: 0.5}
