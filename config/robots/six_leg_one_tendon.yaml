# A six-leg robot with one straight tendon per leg (6 tendons for 6 platform DOF: square). The legs
# stand 60 deg apart on the 0.1 m base circle (0.1 m between neighbouring centrelines, a 40 mm gap
# between the 30 mm-radius rods) and meet the platform at the same angles. Each tendon runs on a
# tangential side of its leg, alternating (psi = 90 deg on even legs, 270 deg on odd ones; on one
# side for all, the six tendon wrenches on the platform would not be independent), so one pull bends
# its leg sideways and shortens it. Tendons only pull: the workspace lies around the pretensioned
# home pose (every tendon at a few N), from which each tension can rise or fall.
#   pcr render --robot config/robots/six_leg_one_tendon.yaml --out out/six_leg.png
# Units SI; frames as in paper.yaml; tension order leg0_t0, leg1_t0, ..., leg5_t0.
name: six_leg_one_tendon
platform: true
platform_joint: spherical
# discretisation: all six strain modes at order 1 (the accurate preset, 12 per leg), 5 Gauss points:
# within 0.00995 mm of the converged statics (docs/model.md, "Convergence of routed tendons"); order
# 2 is within 0.0003 mm, but its 132 unknowns make the inverse's dense sensitivity solve slow on a
# loaded machine (docs/model.md)
orders: {bend_x: 1, bend_y: 1, torsion: 1, shear_x: 1, shear_y: 1, elongation: 1}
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
legs:                          # base_angle_deg defaults to 360 i / 6: 0, 60, ..., 300
  - tendons: [{angle_deg: 90, offset: 0.02}]
  - tendons: [{angle_deg: 270, offset: 0.02}]
  - tendons: [{angle_deg: 90, offset: 0.02}]
  - tendons: [{angle_deg: 270, offset: 0.02}]
  - tendons: [{angle_deg: 90, offset: 0.02}]
  - tendons: [{angle_deg: 270, offset: 0.02}]
