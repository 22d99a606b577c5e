"""rclpy nodes around pcr_core: inverse (target -> nine tensions), simulator (tensions -> pose),
trajectory (setpoints + tracking error), and a one-process bringup. See msgs_doc/ for the contract."""


#: A signal arrived while the package was being imported (the SystemExit may have been swallowed by a
#: ``__del__`` running at that moment; runtime.run_nodes checks this and exits 0 at once).
early_signal = False


def _exit_quietly(signum, frame):
    global early_signal
    early_signal = True
    raise SystemExit(0)


def _early_signal_handlers():
    """A node executable (``ros2 run pcr_ros inverse_node``) imports this package first: SIGINT/SIGTERM
    during the seconds of imports before ``main`` exit 0 without a traceback (runtime.run_nodes
    installs the real handlers). Other importers (tests, the CLI) are left alone."""
    import os
    import signal
    import sys
    import threading

    exe = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if exe in ("inverse_node", "simulator_node", "trajectory_node", "bringup") \
            and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _exit_quietly)
        signal.signal(signal.SIGTERM, _exit_quietly)


_early_signal_handlers()
