"""Benchmarks (``pcr bench ...``): one module per benchmark, shared helpers in ``common``.

- ``common``: timing statistics, machine info and load, JSON + table output, reference numbers.
- ``ann``: ANN single-query latency and batch throughput vs a warm physics solve (``pcr bench ann``).
- ``statics`` / ``inverse``: ``pcr bench statics|convergence`` and ``pcr bench inverse``.

The ROS benchmarks live in the ROS package (they need the ROS client library) and register
themselves through the CLI's entry points.
"""
