# A single tendon-driven continuum robot (no platform): one soft rod clamped at the base origin,
# four straight tendons 90 deg apart at 20 mm (inside the 30 mm rod), free tip. Its "platform" pose
# is the tip frame; platform_mass and external_force / external_moment act at the tip. Opposite
# tendons bend it in opposite directions, so it reaches around its straight rest pose.
#   pcr render --robot config/robots/single_four_tendon.yaml --out out/single.png
# Units SI; base frame z along the unloaded rod, x = the rod's body x (tendon leg0_t0's side).
# Tension order leg0_t0 .. leg0_t3.
name: single_four_tendon
platform: false                # only with exactly one leg
gravity: [0.0, 0.0, 0.0]       # m/s^2, base frame
platform_mass: 0.0             # kg, a tip mass here
tension_min: 0.0               # N
tension_max: 20.0              # N
legs:
  - base_angle_deg: 0          # body x = base x
    base_radius: 0.0           # the rod stands at the base origin
    length: 0.3                # m
    rod_radius: 0.03           # m
    youngs_modulus: 1.0e+6     # Pa
    poisson_ratio: 0.5
    density: 1000              # kg/m^3
    tendons:
      - {angle_deg: 0, offset: 0.02}
      - {angle_deg: 90, offset: 0.02}
      - {angle_deg: 180, offset: 0.02}
      - {angle_deg: 270, offset: 0.02}
