"""The ROS benchmarks (numbers, not tests) and the process plumbing they share with the ROS tests.

- :mod:`pcr_ros.bench.latency`: ``pcr bench ros``, end-to-end latency target -> tensions and the
  simulator's solve rate.
- :mod:`pcr_ros.bench.jitter`: ``pcr bench jitter``, output gaps of the nodes beside a bare rclpy echo
  node (:mod:`pcr_ros.bench.echo_node`).
- :mod:`pcr_ros.bench.closed_loop`: ``pcr bench closed-loop``, closed-loop tracking against a nominal
  and a mismatched plant.
- :mod:`pcr_ros.bench.harness`: the installed node executables in their own processes
  (``NodeProcess``) and an in-process rclpy probe (``Probe``), used by these benches and the tests.
"""
