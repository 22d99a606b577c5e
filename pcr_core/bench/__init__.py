"""Benchmarks (``pcr bench ...``): one module per benchmark, shared helpers in ``common``.

- ``common``: timing statistics, machine info and load, JSON + table output, reference numbers.
- ``ann``: ANN single-query latency and batch throughput vs a warm physics solve (``pcr bench ann``).

The statics and inverse benchmarks move here from ``pcr_core/bench_*.py``; the ROS benchmark stays in
``pcr_ros`` (it needs rclpy) and is registered through the CLI's entry points.
"""
