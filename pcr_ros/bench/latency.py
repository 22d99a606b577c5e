"""``pcr bench ros``: end-to-end latency target -> tensions with inverse_node in its own process, and
the simulator node's warm-started solve rate. A benchmark (numbers), not a test.

Latency is measured two ways, both over DDS on this machine, at each send rate:

- ``point``: geometry_msgs/Point on ``target`` -> std_msgs/Float64MultiArray on ``tensions`` (the
  contract topics). Messages carry no id, so the i-th answer is paired with the i-th target; valid only
  when nothing was dropped (else reported as n/a). Drops are the node's own ``skipped`` count (the
  sequence gaps of the targets it took).
- ``stamped``: geometry_msgs/PointStamped on ``target_stamped`` -> sensor_msgs/JointState on
  ``tension_state`` (published by the same callback right after ``tensions``), paired by the echoed
  stamp: exact per message, drops counted exactly.

Sender and receiver are one rclpy node of this process, single-threaded: between two sends it
waits in the executor, so an answer is timestamped as soon as it arrives (no GIL hand-off). Before
each burst one message is answered (the path matched out and back, on both sides of the discovery);
after it the run drains until the node's /diagnostics have accounted for every message sent (taken,
overwritten or ignored) and the last answer is in: no result depends on how loaded the machine is.

``--qos-depth`` and ``--cpu-dma-latency`` set inverse_node's ``qos_depth`` (1: latest wins, a
target that arrives while the node is busy overwrites the waiting one; the sender's own hiccups send
two targets back to back now and then) and ``cpu_dma_latency_us`` (the CPUs kept out of halting
between messages); docs/ros.md, "Real-time behaviour", has runs with both settings.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id

#: (sec, nanosec) stamp of the stamped path's first target, answered before the measured ones (1, i)
HELLO_ID = (2, 0)


def _circle_targets(model, n: int) -> np.ndarray:
    """n distinct targets on a 10 mm circle inside the model's workspace (one turn)."""
    lo, hi = model.domain.lo, model.domain.hi
    c = 0.5 * (lo + hi)
    s = np.arange(n) / n * 2 * np.pi
    pts = np.stack([c[0] + 0.01 * np.cos(s), c[1] + 0.01 * np.sin(s), np.full(n, c[2])], axis=1)
    inside = model.in_workspace(pts)
    return pts if np.all(inside) else np.repeat(c[None, :], n, axis=0) + 1e-6 * np.arange(n)[:, None]


class _Receiver:
    """One subscription (``tensions`` or ``tension_state``) recording perf_counter receive times
    (spun by ``_send``); only the topic being measured is subscribed."""

    def __init__(self, probe: Probe, ns: str, path: str):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.plain, self.stamped = [], {}
        self._node, self.path = probe.node, path
        if path == "point":
            self._sub = probe.node.create_subscription(
                Float64MultiArray, f"{ns}/tensions", lambda m: self.plain.append(time.perf_counter()), qos
            )
        else:
            self._sub = probe.node.create_subscription(JointState, f"{ns}/tension_state", self._on_state, qos)

    def _on_state(self, msg):
        self.stamped[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.perf_counter()

    def hello(self, probe: Probe, publish) -> bool:
        """``publish()`` a message that is not measured until its answer arrives here (plain: any
        tensions; stamped: the one stamped ``HELLO_ID``), then wait until its slew ramp is over."""
        if self.path == "point":
            answered = lambda: bool(self.plain)  # noqa: E731
        else:
            answered = lambda: HELLO_ID in self.stamped  # noqa: E731
        return probe.handshake(lambda: answered() or publish(), answered, ANSWER_S) and probe.spin_until(
            lambda: self.quiet(0.5), ANSWER_S
        )

    def quiet(self, seconds: float) -> bool:
        """Something arrived, and nothing for ``seconds`` s since (a slew ramp is over)."""
        last = max([*self.plain, *self.stamped.values()], default=None)
        return last is not None and time.perf_counter() - last > seconds

    def clear(self) -> None:
        self.plain.clear()
        self.stamped.clear()

    def close(self):
        self._node.destroy_subscription(self._sub)


def _send(probe: Probe, publish, n: int, rate_hz: float, done=None, drain_s: float = 1.0):
    """Publish n messages at rate_hz, handling arrivals in between (executor waits until the next send
    is due); then drain: until ``done()``, at most ``drain_s`` s (no ``done``: ``drain_s`` s). Returns
    the send times (perf_counter)."""
    period = 1.0 / rate_hz
    t0 = time.perf_counter() + 0.05
    sent = np.empty(n)
    spin = probe.executor.spin_once
    for i in range(n):
        due = t0 + i * period
        while True:
            left = due - time.perf_counter()
            if left <= 0:
                break
            spin(timeout_sec=left)
        sent[i] = time.perf_counter()
        publish(i)
    if done is None:
        probe.spin_for(drain_s)
    else:
        probe.spin_until(done, drain_s)
    return sent


def _stats(lat_s) -> dict:
    lat = np.asarray(lat_s) * 1e3
    if not lat.size:
        return dict(median_ms=None, p99_ms=None, max_ms=None)
    return dict(
        median_ms=float(np.median(lat)), p99_ms=float(np.percentile(lat, 99)), max_ms=float(lat.max())
    )


def bench_inverse(
    rates=(100.0, 500.0, 1000.0),
    duration_s: float = 3.0,
    model_path: str = "",
    progress=None,
    mode: str = "ann",
    cpu_dma_latency_us: int = -1,
    status=None,
    qos_depth: int = 1,
) -> list[dict]:
    """Rows per rate and path (see the module docstring). ``cpu_dma_latency_us``, ``qos_depth``:
    inverse_node's parameters (>= 0: its PM QoS request; its topics' history depth, 1 = latest
    wins); ``status`` (dict) receives the node's ``cpu_dma_latency`` diagnostics value."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point, PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from pcr_ros.robot_source import load_model

    model = load_model(model_path)
    domain = random_domain_id()
    ns = "/bench_ros"
    node = NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": model_path,
            "diagnostics_period": 0.5,
            "mode": mode,
            "command_timeout": 0.0,
            "cpu_dma_latency_us": int(cpu_dma_latency_us),
            "qos_depth": int(qos_depth),
        },
        namespace=ns,
    )
    status = {} if status is None else status
    probe = Probe(domain, "pcr_bench")
    rows = []
    diag = []  # (compute_ms_mean, messages) windows of our inverse_node
    # the node's cumulative counts from its latest /diagnostics, and how many of those arrived
    counts = {"skipped": 0, "received": 0, "unstamped_ignored": 0, "reports": 0}
    try:
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diag(arr):
            for st in arr.status:
                if st.name.startswith(f"{ns}/inverse_node"):
                    kv = {k.key: k.value for k in st.values}
                    for key in ("skipped", "received", "unstamped_ignored"):
                        counts[key] = int(kv.get(key, counts[key]))
                    counts["reports"] += 1
                    status["cpu_dma_latency"] = kv.get("cpu_dma_latency", "n/a")
                    n = int(kv.get("messages_in_window", 0))
                    if n:
                        diag.append(
                            (
                                float(kv["compute_ms_mean"]),
                                n,
                                float(kv.get("compute_ms_max", 0.0)),
                                float(kv.get("compute_ms_p50", kv["compute_ms_mean"])),
                            )
                        )

        def accounted() -> int:
            """Targets the node has taken, found overwritten (latest wins) or ignored, so far."""
            return counts["received"] + counts["skipped"] + counts["unstamped_ignored"]

        def fresh_report() -> None:
            """Wait for a /diagnostics published after this call (counts of the current state)."""
            seen = counts["reports"]
            probe.spin_until(lambda: counts["reports"] > seen + 1, ANSWER_S)

        probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pub_p = probe.node.create_publisher(Point, f"{ns}/target", qos)
        pub_s = probe.node.create_publisher(PointStamped, f"{ns}/target_stamped", qos)
        if not probe.spin_until(
            lambda: (
                pub_p.get_subscription_count()
                and pub_s.get_subscription_count()
                and probe.node.count_publishers(f"{ns}/tensions")
                and probe.node.count_publishers(f"{ns}/tension_state")
            ),
            STARTUP_S,
        ):
            raise RuntimeError("inverse_node did not come up:\n" + node.log)

        def stamped(stamp, p):
            m = PointStamped()
            m.header.stamp = stamp
            m.header.frame_id = "pcr_base"
            m.point.x, m.point.y, m.point.z = (float(v) for v in p)
            return m

        for rate in rates:
            n = max(int(rate * duration_s), 10)
            targets = _circle_targets(model, n)
            for path in ("point", "stamped"):
                rx = _Receiver(probe, ns, path)
                # one target answered on this path first: matched out and back, on both sides (the
                # node publishes only to subscriptions its writer has matched), then its ramp is over
                if path == "point":

                    def pub(i, _t=targets):
                        pub_p.publish(Point(x=float(_t[i, 0]), y=float(_t[i, 1]), z=float(_t[i, 2])))

                    def hello(_pub=pub):
                        _pub(0)
                else:

                    def pub(i, _t=targets):
                        pub_s.publish(stamped(Time(sec=1, nanosec=i), _t[i]))  # an id, echoed back

                    def hello(_t=targets):
                        pub_s.publish(stamped(Time(sec=HELLO_ID[0], nanosec=HELLO_ID[1]), _t[0]))

                if not rx.hello(probe, hello):
                    raise RuntimeError(f"inverse_node did not answer on the {path} path:\n" + node.log)
                fresh_report()
                rx.clear()
                diag.clear()
                skipped0, accounted0 = counts["skipped"], accounted()

                def done(_n=n, _path=path, _rx=rx, _a0=accounted0):
                    # every target of the burst accounted for by the node, and its answers here: the
                    # last target is never overwritten, so its answer is the last one
                    if accounted() - _a0 < _n:
                        return False
                    return _rx.quiet(0.3) if _path == "point" else (1, _n - 1) in _rx.stamped

                sent = _send(probe, pub, n, rate, done, ANSWER_S)
                rx.close()
                if path == "point":
                    # plain tensions cannot be paired with their targets (and slew-ramp steps add
                    # some): the node's own count of overwritten targets is the drop count
                    dropped = counts["skipped"] - skipped0
                    got = np.asarray(rx.plain[:n])
                    lat = got - sent[: len(got)] if dropped == 0 and len(rx.plain) == n else []
                else:
                    ids = [k[1] for k in rx.stamped if k[0] == 1 and 0 <= k[1] < n]
                    dropped = n - len(ids)
                    lat = [rx.stamped[(1, i)] - sent[i] for i in ids]
                w = np.asarray(diag, float).reshape(-1, 4)
                compute = float((w[:, 0] * w[:, 1]).sum() / w[:, 1].sum()) if len(w) else None
                row = dict(
                    rate_hz=float(rate),
                    path=path,
                    mode=mode,
                    sent=n,
                    received=n - dropped,
                    dropped=int(dropped),
                    node_skipped=int(counts["skipped"] - skipped0),
                    **_stats(lat),
                    node_compute_ms=compute,
                    node_compute_ms_max=float(w[:, 2].max()) if len(w) else None,
                    # median of the node's per-window medians (weighted by messages)
                    node_compute_ms_median=float((w[:, 3] * w[:, 1]).sum() / w[:, 1].sum())
                    if len(w)
                    else None,
                )
                rows.append(row)
                if progress:
                    progress(row)
    finally:
        probe.close()
        node.stop()
    return rows


def bench_simulator(
    n_solves: int = 1000, input_rate_hz: float = 1000.0, duration_s: float = 3.0, model_path: str = ""
) -> dict:
    """In-process warm-started solve rate along ANN commands for a 10 mm circle, and the simulator node's
    throughput when commands arrive at ``input_rate_hz``."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from pcr_ros.robot_source import load_model

    model = load_model(model_path)
    robot = model.make_robot()
    tensions = model.predict(_circle_targets(model, n_solves))
    eq = robot.solve(tensions[0])
    robot.solve(tensions[1], guess=eq)  # compiled
    t0 = time.perf_counter()
    iters = []
    for t in tensions:
        eq = robot.solve(t, guess=eq)
        iters.append(eq.iterations)
    warm = time.perf_counter() - t0
    cold_t0 = time.perf_counter()
    for t in tensions[:50]:
        robot.solve(t)
    cold = (time.perf_counter() - cold_t0) / 50
    out = dict(
        in_process_warm_solve_hz=n_solves / warm,
        in_process_warm_solve_ms=warm / n_solves * 1e3,
        in_process_cold_solve_ms=cold * 1e3,
        mean_newton_iterations=float(np.mean(iters)),
    )

    domain = random_domain_id()
    ns = "/bench_sim"
    node = NodeProcess(
        "simulator_node", domain, {"marker_rate_hz": 10.0, "diagnostics_period": 0.5}, namespace=ns
    )
    probe = Probe(domain, "pcr_bench_sim")
    try:
        from diagnostic_msgs.msg import DiagnosticArray

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pub = probe.node.create_publisher(Float64MultiArray, f"{ns}/tensions", qos)
        answers = []  # (header stamp ns: the command's receive time, perf_counter arrival)
        probe.node.create_subscription(
            PointStamped,
            f"{ns}/platform_position",
            lambda m: answers.append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, time.perf_counter())
            ),
            qos,
        )
        counts = {"accounted": 0, "reports": 0}  # commands the node took or found overwritten

        def on_diag(arr):
            for st in arr.status:
                if st.name.startswith(f"{ns}/simulator_node"):
                    kv = {k.key: k.value for k in st.values}
                    counts["accounted"] = sum(int(kv.get(k, 0)) for k in ("received", "skipped"))
                    counts["reports"] += 1

        probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        if not probe.spin_until(
            lambda: (
                pub.get_subscription_count() > 0
                and probe.node.count_publishers(f"{ns}/platform_position") > 0
            ),
            STARTUP_S,
        ):
            raise RuntimeError("simulator_node did not come up:\n" + node.log)
        n = int(input_rate_hz * duration_s)
        seq = np.resize(tensions, (n, tensions.shape[1]))

        def send(i):
            msg = Float64MultiArray()
            msg.data = seq[i].tolist()
            pub.publish(msg)

        # one command answered first (matched out and back: the node's input is best-effort), then quiet
        if not (
            probe.handshake(lambda: answers or send(0), lambda: bool(answers), ANSWER_S)
            and probe.spin_until(lambda: time.perf_counter() - answers[-1][1] > 0.5, ANSWER_S)
        ):
            raise RuntimeError("simulator_node did not answer a command:\n" + node.log)
        reports = counts["reports"]  # a /diagnostics published after the hello was answered
        probe.spin_until(lambda: counts["reports"] > reports + 1, ANSWER_S)
        start_ns = probe.node.get_clock().now().nanoseconds  # answers of the burst: received after it
        accounted0 = counts["accounted"]

        def done():
            return counts["accounted"] - accounted0 >= n and time.perf_counter() - answers[-1][1] > 0.3

        sent = _send(probe, send, n, input_rate_hz, done, ANSWER_S)
        got = [t for stamp, t in answers if stamp >= start_ns]
        span = (got[-1] - sent[0]) if got else float("nan")
        out.update(
            node_input_rate_hz=input_rate_hz,
            node_commands=n,
            node_answered=len(got),
            node_dropped=n - len(got),
            node_output_rate_hz=len(got) / span if got else 0.0,
        )
    finally:
        probe.close()
        node.stop()
    return out


def run(
    rates,
    duration_s: float,
    model_path: str = "",
    sim_rate_hz: float = 1000.0,
    progress=None,
    mode: str = "ann",
    cpu_dma_latency_us: int = -1,
    qos_depth: int = 1,
) -> dict:
    """``mode``: inverse_node's mode (ann | ann+refine | physics); with physics the simulator part is
    skipped (it does not depend on the inverse's mode). ``cpu_dma_latency_us``: inverse_node's
    parameter (-1: the system's idle states); ``qos_depth``: its topics' history depth."""
    import os

    load_before = os.getloadavg()[0]
    status = {}
    inverse = bench_inverse(
        rates, duration_s, model_path, progress, mode, cpu_dma_latency_us, status, qos_depth
    )
    simulator = (
        None
        if mode == "physics"
        else bench_simulator(input_rate_hz=sim_rate_hz, duration_s=duration_s, model_path=model_path)
    )
    return dict(
        mode=mode,
        inverse_latency=inverse,
        simulator=simulator,
        environment=dict(
            python=platform.python_version(),
            machine=platform.machine(),
            cpus=os.cpu_count(),
            rmw=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
            load_average_1min_before=load_before,
            cpu_dma_latency_us=int(cpu_dma_latency_us),
            qos_depth=int(qos_depth),
            node_cpu_dma_latency=status.get("cpu_dma_latency", "n/a"),
            load_average_1min_after=os.getloadavg()[0],
        ),
        targets=dict(median_ms=1.0, p99_ms=3.0, dropped_at_500hz=0, simulator_warm_solve_hz=500.0),
    )


def format_table(res: dict) -> str:
    def f(v, fmt="{:.3f}"):
        return "n/a" if v is None else fmt.format(v)

    lines = [
        f"inverse_node (mode {res.get('mode', 'ann')}) end-to-end latency (target -> tensions, separate "
        "process, DDS; dropped = targets without an answer; skipped = of them, overwritten in the node's "
        "input queue while it was busy (qos_depth))",
        f"{'rate [Hz]':>10} {'path':>8} {'sent':>6} {'dropped':>8} {'skipped':>8} {'median [ms]':>12} "
        f"{'p99 [ms]':>9} "
        f"{'max [ms]':>9} {'node compute mean / median [ms]':>32}",
    ]
    for r in res["inverse_latency"]:
        lines.append(
            f"{r['rate_hz']:>10.0f} {r['path']:>8} {r['sent']:>6} {r['dropped']:>8} "
            f"{r.get('node_skipped', 0):>8} "
            f"{f(r['median_ms']):>12} {f(r['p99_ms']):>9} {f(r['max_ms']):>9} "
            f"{f(r.get('node_compute_ms')) + ' / ' + f(r.get('node_compute_ms_median')):>32}"
        )
    s = res["simulator"]
    env = res["environment"]
    if s is None:
        lines += [
            f"load average (1 min) before / after: {env['load_average_1min_before']:.2f} / "
            f"{env['load_average_1min_after']:.2f} on {env['cpus']} CPUs; CPU idle states: "
            f"{env.get('node_cpu_dma_latency', 'n/a')} (inverse_node cpu_dma_latency_us "
            f"{env.get('cpu_dma_latency_us', -1)}); inverse_node qos_depth {env.get('qos_depth', 1)}",
            "goal (mode physics): no drops at 1000 Hz, node compute median <= 0.3 ms (quiet machine)",
        ]
        return "\n".join(lines)
    lines += [
        "",
        "simulator (GVS forward statics, warm-started along ANN commands for a 10 mm circle)",
        f"  in-process warm solve: {s['in_process_warm_solve_hz']:.0f} Hz "
        f"({s['in_process_warm_solve_ms']:.3f} ms, {s['mean_newton_iterations']:.2f} Newton iterations; "
        f"cold {s['in_process_cold_solve_ms']:.2f} ms)",
        f"  simulator_node at {s['node_input_rate_hz']:.0f} Hz input: "
        f"{s['node_answered']}/{s['node_commands']}"
        f" answered ({s['node_dropped']} dropped), {s['node_output_rate_hz']:.0f} Hz out",
        f"load average (1 min) before / after: {res['environment']['load_average_1min_before']:.2f} / "
        f"{res['environment']['load_average_1min_after']:.2f} on {res['environment']['cpus']} CPUs",
        "targets: median <= 1 ms, p99 <= 3 ms, no drops at 500 Hz; simulator warm solve >= 500 Hz",
    ]
    return "\n".join(lines)
