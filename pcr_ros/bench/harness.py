"""Run installed node executables as separate processes and talk to them over DDS.

Used by the ROS integration tests and the benchmarks beside it: ``executable(name)`` does the look-up that
``ros2 run pcr_ros <name>`` does (ament index -> <prefix>/lib/pcr_ros/<name>); ``NodeProcess`` starts
it with ``--ros-args``; ``Probe`` is an in-process rclpy node on its own context and domain.
"""

from __future__ import annotations

import gc
import math
import os
import random
import signal
import subprocess
import sysconfig
import tempfile
import time
import warnings
from pathlib import Path

from pcr_ros.client import close_private_node, spin_until_deadline

#: Deadlines for the ROS tests and benchmarks, s. A wait ends as soon as its condition holds, so these
#: only bound a failure; they are generous because with every core busy (load 30 on 2 cores) a node's
#: imports and start-up take minutes and one answer can take seconds. ``STARTUP_S``: a node process up
#: and its endpoints discovered; ``ANSWER_S``: an answer, a count or a state change after a message.
STARTUP_S = 600.0
ANSWER_S = 120.0


def executable(name: str) -> Path:
    """<prefix>/lib/pcr_ros/<name> via the ament index (AMENT_PREFIX_PATH, else this interpreter's prefix)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    if not os.environ.get("AMENT_PREFIX_PATH"):
        os.environ["AMENT_PREFIX_PATH"] = sysconfig.get_paths()["data"]
    try:
        prefix = Path(get_package_prefix("pcr_ros"))
    except PackageNotFoundError as exc:
        raise FileNotFoundError(f"pcr_ros is not in the ament index ({exc}); run ./run.sh setup") from None
    exe = prefix / "lib" / "pcr_ros" / name
    if not os.access(exe, os.X_OK):
        raise FileNotFoundError(f"{exe} missing or not executable")
    return exe


def random_domain_id() -> int:
    """A DDS domain for one test session / benchmark run (avoids cross-talk with other runs here);
    ROS_DOMAIN_ID when it is set (colcon test, a user's own domain)."""
    if os.environ.get("ROS_DOMAIN_ID", "").strip().isdigit():
        return int(os.environ["ROS_DOMAIN_ID"])
    return random.SystemRandom().randint(20, 200)


def ros_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _param_arg(name: str, value) -> str:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        text = "[" + ",".join(repr(float(x)) for x in value) + "]"
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, str):
        text = value if value else "''"
    else:
        text = str(value)
    return f"{name}:={text}"


class NodeProcess:
    """One node executable in its own process; logs go to a temporary file (``log``)."""

    def __init__(
        self,
        name: str,
        domain_id: int,
        params: dict | None = None,
        namespace: str = "",
        remaps: dict | None = None,
        extra_args=(),
        command=None,
        env: dict | None = None,
    ):
        """``command``: argv to run instead of the installed executable ``name`` (e.g.
        ``[sys.executable, "-m", "pcr_ros.bench.echo_node"]``); ``env``: variables set on top of
        :func:`ros_env`'s."""
        self.name = name
        exe = [str(executable(name))] if command is None else [str(c) for c in command]
        cmd = [*exe, *extra_args, "--ros-args"]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        for src, dst in (remaps or {}).items():
            cmd += ["-r", f"{src}:={dst}"]
        for k, v in (params or {}).items():
            cmd += ["-p", _param_arg(k, v)]
        self.cmd = cmd
        self._logfile = tempfile.NamedTemporaryFile(prefix=f"pcr_{name}_", suffix=".log", delete=False)
        self.log_path = Path(self._logfile.name)
        self.proc = subprocess.Popen(
            cmd,
            env={**ros_env(domain_id), **(env or {})},
            stdout=self._logfile,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def log(self) -> str:
        if not self._logfile.closed:
            self._logfile.flush()
        return self.log_path.read_text(errors="replace")

    @property
    def rss_mb(self) -> float | None:
        """Resident memory of the process, MB (Linux /proc), None if unknown."""
        try:
            for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        except OSError:
            return None
        return None

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT (Ctrl-C), then SIGKILL if it does not end within ``timeout``."""
        if self.alive:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._logfile.close()
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class Probe:
    """An rclpy node on a private context (domain ``domain_id``) with a spin-until helper."""

    def __init__(self, domain_id: int, name: str = "pcr_probe"):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        # What the process holds so far moves to the permanent generation: the collections that run
        # while the probe listens only walk what came after (a full one can pause it for longer than
        # a node's input timeout when a test session has built up many objects).
        gc.freeze()
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(f"{name}_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate, timeout: float, step=None) -> bool:
        """Spin until ``predicate()`` is true (returns True) or ``timeout`` s pass (False);
        ``step()`` is called between spins (e.g. to re-publish)."""
        return spin_until_deadline(self.executor, predicate, time.monotonic() + timeout, step, period=0.02)

    def wait_for_subscriber(self, publisher, timeout: float = STARTUP_S) -> bool:
        """``publisher`` has matched a subscription (this side of the discovery)."""
        return self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout)

    def wait_for_publisher(self, subscription_topic: str, timeout: float = STARTUP_S) -> bool:
        """Someone publishes ``subscription_topic`` (the ROS graph)."""
        return self.spin_until(lambda: self.node.count_publishers(subscription_topic) > 0, timeout)

    def handshake(self, publish, answered, timeout: float = STARTUP_S, period: float = 1.0) -> bool:
        """``publish()`` every ``period`` s until ``answered()`` (True), or ``timeout`` s (False): the
        path out and back is matched on both sides. Discovery is asymmetric: a publisher that sees a
        subscription may still write before that subscription has matched it (lost on a best-effort
        input), and a node publishes only once its writer has matched our reader; only an answer proves
        both."""
        last = [-math.inf]

        def step():
            if time.monotonic() - last[0] >= period:
                last[0] = time.monotonic()
                publish()

        return self.spin_until(answered, timeout, step)

    def call(self, client, request, timeout: float = 60.0, resend_after: float | None = None):
        """The response of one service call, spinning the probe; within ``timeout`` s in all.

        ``resend_after``: for a request that may be sent twice (a query, a set to the same value):
        after that many seconds without an answer the pending request is dropped and sent again. A
        request sent right after ``wait_for_service`` can go unanswered: the server may not yet have
        discovered the client's response reader (ROS 2 services over DDS match each side's reader
        independently); rmw_fastrtps waits a moment for it, then drops the answer for good (the
        server's process prints "failed to send response (timeout): client will not receive
        response")."""
        deadline = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available")
        sent = 0
        while True:
            future = client.call_async(request)
            sent += 1
            window = deadline - time.monotonic()
            if resend_after is not None:
                window = min(window, resend_after)
            if self.spin_until(future.done, max(window, 0.0)):
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() < deadline:  # in the test log's warnings summary: how often it happens
                warnings.warn(
                    f"service {client.srv_name}: no answer in {window:.3g} s, request sent again",
                    stacklevel=2,
                )
            else:
                raise TimeoutError(
                    f"service {client.srv_name} did not answer ({sent} requests in {timeout:g} s)"
                )

    def close(self) -> None:
        close_private_node(self.executor, self.node, self.context)
