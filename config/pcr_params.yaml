# Parameters of the three pcr_ros nodes, for --params-file (ros2 run) or a launch file.
#   ros2 run pcr_ros inverse_node --ros-args --params-file config/pcr_params.yaml
# (installed copy: $(ros2 pkg prefix pcr_ros)/share/pcr_ros/config/pcr_params.yaml)
# Every value here is the node's default: edit what you need. Floats keep their decimal point
# (15.0, not 15): a ROS double parameter does not accept an integer. Units: m, N, s, Hz.
# The full list with ranges: <node> --help, or msgs_doc/README.md.
inverse_node:
  ros__parameters:
    mode: ann                 # ann | ann+refine | physics
    model_path: ""            # "" = the shipped model
    tension_min: 0.0          # N, lowest tension ever published
    tension_max: 20.0         # N, highest tension ever published
    max_slew_rate: 200.0      # N/s, 0 = no limit
    startup_wait: 1.0         # s: start the slew ramp from measured_tensions if they arrive this soon
    max_target_distance: 0.2  # m from the rest position; farther targets are refused
    feedback_enabled: false   # integral correction from platform_position
    integral_gain: 20.0       # 1/s
    integral_limit: 0.01      # m per axis (anti-windup)
    frame_id: pcr_base
    qos_depth: 1              # 1 = latest wins; 10 for a 1 kHz physics stream (queues bursts)
    cpu_dma_latency_us: -1    # -1 = system setting; 0 keeps the CPUs from halting (1 kHz; needs write access to /dev/cpu_dma_latency)
    measured_tension_margin: 1.0  # N: measured_tensions beyond [tension_min, tension_max] by more -> WARN

simulator_node:
  ros__parameters:
    noise_std: 0.0            # m, Gaussian noise on platform_position
    seed: 0
    marker_rate_hz: 10.0      # Hz, robot_markers for RViz (0 = off)
    frame_id: pcr_base

trajectory_node:
  ros__parameters:
    shape: circle             # circle | figure8 | helix | line | waypoints
    size: 0.01                # m (radius, half-width, amplitude)
    period: 4.0               # s per cycle
    cycles: 3                 # 0 = until stopped
    rate_hz: 50.0             # Hz, setpoint rate
    exit_when_done: true      # end the process after the last cycle
    waypoints_file: ""        # shape waypoints: CSV (x,y,z rows, m) or YAML list of [x, y, z]
    feedback_timeout: 1.0     # s without platform_position / tension_state -> /diagnostics WARN
    output_csv: ""            # tracking samples, streamed while running ("" = none)
    output_plot: ""           # tracking figure (PNG) at the end ("" = none)
    plot_title: ""            # its title, e.g. the controller ("" = the path)
    frame_id: pcr_base
