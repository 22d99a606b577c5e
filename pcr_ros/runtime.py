"""Process entry points: ``--help`` without ROS, rclpy init/spin, clean shutdown on Ctrl-C / SIGTERM."""
from __future__ import annotations

import sys
from typing import Callable, Sequence

from pcr_ros.params import Param, help_text


class StartupError(Exception):
    """A node cannot start (invalid start-up parameter, unreadable model file): exit 2 with the reason."""


def wants_help(argv: Sequence[str]) -> bool:
    args = list(argv[1:])
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return "-h" in args or "--help" in args


def user_args(argv: Sequence[str]) -> list[str]:
    """Arguments before/after --ros-args ... (ROS arguments stripped), program name excluded."""
    from rclpy.utilities import remove_ros_args

    return remove_ros_args(args=list(argv))[1:]


def run_nodes(factories: Sequence[Callable[[], object]], argv=None, title: str = "",
              specs: Sequence[Param] = (), multithreaded: bool = False) -> int:
    """Create the nodes, spin them until Ctrl-C / SIGTERM or until a node's ``finished`` future is done.

    A node may expose ``finished`` (rclpy Future) and ``exit_code`` (int): the process then ends
    when its job is done (trajectory node after its cycles).
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print(help_text(title, specs))
        return 0
    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)

    rclpy.init(args=argv)
    nodes = []
    rc = 0
    try:
        for make in factories:
            nodes.append(make())
        executor = MultiThreadedExecutor(num_threads=len(nodes) + 1) if multithreaded \
            else SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        finishing = [n for n in nodes if getattr(n, "finished", None) is not None]
        if finishing:
            executor.spin_until_future_complete(finishing[0].finished)
            rc = int(getattr(finishing[0], "exit_code", 0) or 0)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f"{title.split(':')[0] or 'pcr_ros'}: error: {exc}", file=sys.stderr)
        rc = 2
    finally:
        for node in reversed(nodes):
            try:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
            except Exception:  # shutting down: nothing useful left to do with it
                pass
        rclpy.try_shutdown()
    return rc
