# A plausible plant that differs from the model the inverse was built from (pcr_core.plant.Plant).
# Use: simulator_node --ros-args -p robot:=config/plant_mismatch.yaml   (or Plant.from_file(...)).
# Keys: robot (preset, robot file relative to this one, or a mapping), the plant effects below,
# and any robot parameter (pcr_core.config.RobotConfig) applied to that robot.
robot: accurate                  # the same nominal robot as the shipped model ...
stiffness_scale: 1.2             # ... but E (and G) 20 % higher than the model's
gravity: [0.0, 0.0, -9.81]       # m/s^2, base frame: gravity on (legs and platform); the model has none
platform_mass: 0.05              # kg, 50 g platform
actuator_time_constant: 0.03     # s, first-order lag of every tension (30 ms)
# N, per tendon [leg0 t0..t2, leg1 t0..t2, leg2 t0..t2]: two miscalibrated load cells, +0.5 N each
tension_bias: [0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
measurement_noise_std: 0.0       # m, per axis (position)
measurement_delay: 0.0           # s
seed: 0
