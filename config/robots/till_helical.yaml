# John Till's helical-routing tendon robot (github.com/JohnDTill/ContinuumRobotExamples,
# 01_Statics/06_Tendon_Robot_Variants/Cpp_2): a single steel rod, 0.5 m long, 1 mm radius, clamped
# at the base and free at the tip, four tendons on spacer disks 15.06 mm from the centreline, each
# winding one full turn about the rod over its length; gravity acts along base +x (the rod is
# horizontal). His program's tip positions for several tensions: tests/data/till_tendon_variants.json
# (made by tests/data/make_till_tendon_variants.py).
# The tendons run outside the 1 mm backbone, through spacer disks (spacer_radius: offsets up to it are
# allowed; the disks' mass and stiffness are not modelled, as in his program).
# Units SI. Base frame = his: origin at the rod's base, z along the unloaded rod, x = body x of the
# rod (tendon leg0_t0 starts there). Tension order leg0_t0 .. leg0_t3 = his tau(0) .. tau(3).
name: till_helical
platform: false                # a single continuum robot; the "platform" pose is the tip frame
gravity: [9.81, 0.0, 0.0]      # m/s^2, base frame: his g = 9.81 along +x
platform_mass: 0.0             # kg, nothing at the tip
# Discretisation: the cheapest that matches his tips to 1e-6 L in every case of the reference (worst
# 2.6e-7 L; the convergence table is in docs/robots.md, "Till's helical robot").
orders: {bend_x: 8, bend_y: 8, torsion: 6, shear_x: 4, shear_y: 4, elongation: 4}
n_gauss: 40
tension_min: 0.0               # N
tension_max: 20.0              # N (his example pulls tendon 0 with 15 N)
legs:
  - base_angle_deg: 0
    base_radius: 0.0           # the rod stands at the base origin
    length: 0.5                # m
    rod_radius: 0.001          # m, solid steel rod
    spacer_radius: 0.02        # m, the spacer disks that carry the tendons at 15.06 mm
    youngs_modulus: 2.0e+11    # Pa (200 GPa)
    poisson_ratio: 0.25        # his G = 80 GPa = E / (2 (1 + nu))
    density: 8000              # kg/m^3
    tendons:                   # psi(s) = psi0 + 2 pi s / L: one counter-clockwise turn about +z
      - {angle_deg: 0, offset: 0.01506, tip_offset: 0.01506, helix_turns: 1.0}
      - {angle_deg: 90, offset: 0.01506, tip_offset: 0.01506, helix_turns: 1.0}
      - {angle_deg: 180, offset: 0.01506, tip_offset: 0.01506, helix_turns: 1.0}
      - {angle_deg: 270, offset: 0.01506, tip_offset: 0.01506, helix_turns: 1.0}
