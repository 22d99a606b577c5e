# A four-leg robot with two converging tendons per leg (8 tendons, redundant for the platform's
# 6 DOF): each leg's tendons sit on its tangential sides (psi = 90 and 270 deg from the radially
# outward body x), so pulling one bends the leg sideways and pulling both shortens it; opposite legs
# together move and tilt the platform. The tendons converge from 25 mm at the base to 15 mm at the
# tip (rho linear in s), inside the 30 mm rod along the whole leg.
#   pcr render --robot config/robots/four_leg_two_tendon.yaml --out out/four_leg.png
# Units SI; frames and tension order as in paper.yaml (leg0_t0, leg0_t1, leg1_t0, ..., leg3_t1).
name: four_leg_two_tendon
platform: true
platform_joint: spherical
# discretisation: all six strain modes at order 2 (18 per leg), 5 Gauss points: within 0.0001 mm
# of the converged statics (docs/model.md, "Convergence of routed tendons"); order 1 (the accurate
# preset) is 0.017 mm off for converging tendons
orders: {bend_x: 2, bend_y: 2, torsion: 2, shear_x: 2, shear_y: 2, elongation: 2}
n_gauss: 5
# flat defaults for every leg (a leg entry may override any of them)
leg_length: 0.3                # m
rod_radius: 0.03               # m
youngs_modulus: 1.0e+6         # Pa
poisson_ratio: 0.5
density: 1000                  # kg/m^3
base_radius: 0.1               # m
platform_radius: 0.1           # m
tension_min: 0.0               # N
tension_max: 20.0              # N
legs:                          # base_angle_deg defaults to 360 i / 4: 0, 90, 180, 270
  - tendons:
      - {angle_deg: 90, offset: 0.025, tip_offset: 0.015}
      - {angle_deg: 270, offset: 0.025, tip_offset: 0.015}
  - tendons:
      - {angle_deg: 90, offset: 0.025, tip_offset: 0.015}
      - {angle_deg: 270, offset: 0.025, tip_offset: 0.015}
  - tendons:
      - {angle_deg: 90, offset: 0.025, tip_offset: 0.015}
      - {angle_deg: 270, offset: 0.025, tip_offset: 0.015}
  - tendons:
      - {angle_deg: 90, offset: 0.025, tip_offset: 0.015}
      - {angle_deg: 270, offset: 0.025, tip_offset: 0.015}
