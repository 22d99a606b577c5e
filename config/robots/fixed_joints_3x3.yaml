# The paper's robot with the legs clamped to the platform (fixed joints) instead of spherical ones:
# each leg's tip frame equals the platform rotation times the leg's base frame, so the legs bend in
# S-shapes and carry moments into the platform; the robot is stiffer and tilts less for the same
# tensions. Three straight tendons per leg as in the paper.
#   pcr render --robot config/robots/fixed_joints_3x3.yaml --out out/fixed_joints.png
# Units SI; frames and tension order as in paper.yaml.
name: fixed_joints_3x3
platform: true
platform_joint: fixed          # tip frame clamped to the platform in the leg's rest orientation
leg_length: 0.3                # m
rod_radius: 0.03               # m
youngs_modulus: 1.0e+6         # Pa
poisson_ratio: 0.5
density: 1000                  # kg/m^3
base_radius: 0.1               # m
platform_radius: 0.1           # m
tendon_offset: 0.02            # m, every tendon (straight: tip_offset = offset, helix_turns = 0)
tendon_angles_deg: [0, 120, 240]
tension_min: 0.0               # N
tension_max: 20.0              # N
# no legs list: the flat keys above give the three legs at leg_angles_deg (0, 120, 240)
leg_angles_deg: [0, 120, 240]
