"""``pcr bench jitter``: output gaps of inverse_node and simulator_node in separate processes under a
steady 200 Hz target stream, against a bare rclpy echo node fed in the same run (this machine's floor).

One sender (this process) publishes, every period, a ``target_stamped`` (a 10 mm circle inside the
model's workspace) and an ``echo_in``; it records when each ``tensions`` (inverse_node),
``platform_position`` (simulator_node, which solves inverse_node's commands) and ``echo_out`` (the echo
node) arrives. For each stream: gap distribution between consecutive arrivals (p50, p99, p99.9, max),
gaps longer than 3 periods, messages received; for the nodes, GC pauses from their /diagnostics
(``gc_pauses``, ``gc_pause_ms_max``), resident memory at start and end, and the load average. The
sender's own hiccups reach the three streams alike, so the difference to the echo floor is the nodes'.
Also the cost of a refused target vs an answered one (``message_costs``, in-process).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id

STREAMS = ("inverse_node", "simulator_node", "echo")


def _gap_stats(arrivals, period_s: float, t0: float = 0.0) -> dict:
    t = np.asarray(arrivals, float)
    g = np.diff(t) * 1e3 if t.size > 1 else np.zeros(0)
    if not g.size:
        return dict(
            received=int(t.size),
            gap_ms_p50=None,
            gap_ms_p99=None,
            gap_ms_p999=None,
            gap_ms_max=None,
            gaps_over_3_periods=0,
            gaps_over_50ms=0,
        )
    return dict(
        received=int(t.size),
        gap_ms_p50=float(np.percentile(g, 50)),
        gap_ms_p99=float(np.percentile(g, 99)),
        gap_ms_p999=float(np.percentile(g, 99.9)),
        gap_ms_max=float(g.max()),
        gaps_over_3_periods=int((g > 3e3 * period_s).sum()),
        gaps_over_50ms=int((g > 50.0).sum()),
        gap_max_at_s=float(t[int(np.argmax(g))] - t0),
    )


def message_costs(context, model_path: str = "", n: int = 2000) -> dict:
    """Cost of one target message in an in-process inverse_node (mode ann, nothing listening): a good
    target vs a refused one (NaN), median thread time, us. Refusals must not cost more than answers
    (a flood of bad messages would starve the good ones)."""
    from geometry_msgs.msg import Point
    from rclpy.parameter import Parameter

    from pcr_ros.bench.latency import _circle_targets
    from pcr_ros.inverse_node import InverseNode

    node = InverseNode(
        "jitter_cost_probe",
        context=context,
        parameter_overrides=[
            Parameter("model_path", value=model_path),
            Parameter("max_slew_rate", value=0.0),
        ],
    )
    try:
        targets = _circle_targets(node.model, n)
        good = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in targets]
        bad = [Point(x=float("nan"), y=0.0, z=0.3)] * n
        out = {}
        for name, msgs in (("good", good), ("refused", bad), ("good_again", good)):
            t = np.empty(n)
            clock = time.thread_time
            for i, m in enumerate(msgs):
                t0 = clock()
                node._on_point(m, None)
                t[i] = clock() - t0
            out[f"{name}_us_median"] = float(np.median(t) * 1e6)
        out["refused_over_good"] = out["refused_us_median"] / out["good_again_us_median"]
        return out
    finally:
        node.destroy_node()


def run(
    duration_s: float = 60.0, rate_hz: float = 200.0, mode: str = "ann", model_path: str = "", progress=None
) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState  # noqa: F401 (tension_state type registered for the graph)
    from std_msgs.msg import Float64MultiArray

    from pcr_core.machine import machine_info
    from pcr_ros.bench.latency import _circle_targets, _send
    from pcr_ros.node_common import input_qos, output_qos
    from pcr_ros.robot_source import load_model

    model = load_model(model_path)
    domain = random_domain_id()
    ns = "/bench_jitter"
    load_before = machine_info()
    procs = {
        # no slew ramp and no command timeout: every output is the answer to a target (the ramp's
        # steps and the hold's re-publications after the stream ends are no message-path gaps)
        "inverse_node": NodeProcess(
            "inverse_node",
            domain,
            {
                "model_path": model_path,
                "mode": mode,
                "diagnostics_period": 1.0,
                "max_slew_rate": 0.0,
                "command_timeout": 0.0,
            },
            namespace=ns,
        ),
        "simulator_node": NodeProcess(
            "simulator_node", domain, {"marker_rate_hz": 0.0, "diagnostics_period": 1.0}, namespace=ns
        ),
        "echo": NodeProcess(
            "echo_node", domain, {}, namespace=ns, command=[sys.executable, "-m", "pcr_ros.bench.echo_node"]
        ),
    }
    probe = Probe(domain, "pcr_bench_jitter")
    arrivals = {k: [] for k in STREAMS}
    diag = {}
    try:
        costs = message_costs(probe.context, model_path)
        node = probe.node
        pub_t = node.create_publisher(PointStamped, f"{ns}/target_stamped", output_qos(1))
        pub_e = node.create_publisher(PointStamped, f"{ns}/echo_in", output_qos(1))
        rec = time.perf_counter
        q = input_qos(1)
        node.create_subscription(
            Float64MultiArray, f"{ns}/tensions", lambda m: arrivals["inverse_node"].append(rec()), q
        )
        node.create_subscription(
            PointStamped, f"{ns}/platform_position", lambda m: arrivals["simulator_node"].append(rec()), q
        )
        node.create_subscription(PointStamped, f"{ns}/echo_out", lambda m: arrivals["echo"].append(rec()), q)

        def on_diag(arr):
            for st in arr.status:
                for name in ("inverse_node", "simulator_node"):
                    if st.name.startswith(f"{ns}/{name}"):
                        diag[name] = {kv.key: kv.value for kv in st.values}

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)

        def ready():
            return (
                pub_t.get_subscription_count()
                and pub_e.get_subscription_count()
                and node.count_publishers(f"{ns}/tensions")
                and node.count_publishers(f"{ns}/echo_out")
                and node.count_publishers(f"{ns}/platform_position")
            )

        if not probe.spin_until(ready, STARTUP_S):
            raise RuntimeError("nodes did not come up:\n" + "\n".join(p.log for p in procs.values()))
        n = max(int(duration_s * rate_hz), 10)
        targets = _circle_targets(model, max(int(4.0 * rate_hz), 10))  # one turn every 4 s
        msg = PointStamped()
        msg.header.frame_id = "pcr_base"
        echo = PointStamped()
        clock = node.get_clock()

        def send(i):
            stamp = clock.now().to_msg()
            p = targets[i % len(targets)]
            msg.header.stamp = stamp
            msg.point.x, msg.point.y, msg.point.z = float(p[0]), float(p[1]), float(p[2])
            pub_t.publish(msg)
            echo.header.stamp = stamp
            pub_e.publish(echo)

        # warm-up, not recorded: 1 s, and until every stream answered (matched out and back)
        sent_warm = [0]

        def warm_step():
            send(sent_warm[0])
            sent_warm[0] += 1
            probe.spin_for(1.0 / rate_hz)

        if not probe.spin_until(
            lambda: sent_warm[0] >= rate_hz and all(arrivals.values()), ANSWER_S, warm_step
        ):
            raise RuntimeError(
                f"no answer on {[k for k, v in arrivals.items() if not v]}:\n"
                + "\n".join(p.log for p in procs.values())
            )
        for k in arrivals:
            arrivals[k].clear()
        rss0 = {k: procs[k].rss_mb for k in ("inverse_node", "simulator_node")}
        gc0 = {k: dict(diag.get(k, {})) for k in ("inverse_node", "simulator_node")}
        period = 1.0 / rate_hz
        last_report = [time.perf_counter()]

        def send_reporting(i):
            send(i)
            if progress and time.perf_counter() - last_report[0] > 10.0:
                last_report[0] = time.perf_counter()
                progress(f"{i / rate_hz:.0f} / {duration_s:.0f} s")

        sent = _send(probe, send_reporting, n, rate_hz, drain_s=0.0)
        t0 = sent[0]
        t_end = time.perf_counter() + 0.1  # arrivals after this are not answers to the stream (e.g. the
        probe.spin_for(1.5)  # command-timeout hold of inverse_node); last diagnostics window
        rss1 = {k: procs[k].rss_mb for k in ("inverse_node", "simulator_node")}
    finally:
        probe.close()
        codes = {k: p.stop() for k, p in procs.items()}
    streams = {}
    for k in STREAMS:
        s = _gap_stats([t for t in arrivals[k] if t <= t_end], period, t0)
        if k != "echo":
            d, d0 = diag.get(k, {}), gc0.get(k, {})
            s.update(
                gc_pauses=int(d.get("gc_pauses", 0)) - int(d0.get("gc_pauses", 0)),
                gc_pause_ms_max=float(d.get("gc_pause_ms_max", "nan")),
                gc_pause_ms_total=float(d.get("gc_pause_ms_total", 0.0))
                - float(d0.get("gc_pause_ms_total", 0.0)),
                rss_mb_start=rss0.get(k),
                rss_mb_end=rss1.get(k),
                exit_code=codes[k],
            )
        streams[k] = s
    floor = streams["echo"]["gap_ms_p999"]
    for k in ("inverse_node", "simulator_node"):
        v = streams[k]["gap_ms_p999"]
        streams[k]["p999_over_echo_ms"] = None if v is None or floor is None else v - floor
    return dict(
        rate_hz=float(rate_hz),
        duration_s=float(duration_s),
        sent=int(n),
        mode=mode,
        gc_policy=os.environ.get("PCR_ROS_GC", "timer"),
        streams=streams,
        message_costs=costs,
        machine_before=load_before,
        machine_after=machine_info(),
        goals=dict(p999_over_echo_ms=2.0, gap_ms_max=50.0),
    )


def format_table(res: dict) -> str:
    def f(v, fmt="{:.2f}"):
        return "n/a" if v is None else fmt.format(v)

    head = (
        f"output gaps at {res['rate_hz']:.0f} Hz for {res['duration_s']:.0f} s ({res['sent']} targets, mode "
        f"{res['mode']}, GC policy {res['gc_policy']}), separate processes, ms"
    )
    lines = [
        head,
        f"{'stream':<16}{'received':>9}{'p50':>8}{'p99':>8}{'p99.9':>8}{'max':>8}{'>3 per.':>9}"
        f"{'GC pauses':>10}{'GC max':>8}{'RSS MB start/end':>18}",
    ]
    for k, s in res["streams"].items():
        gc = f"{s['gc_pauses']:>10}{f(s['gc_pause_ms_max']):>8}" if "gc_pauses" in s else f"{'-':>10}{'-':>8}"
        rss = (
            f"{f(s['rss_mb_start'], '{:.0f}')}/{f(s['rss_mb_end'], '{:.0f}')}" if "rss_mb_start" in s else "-"
        )
        lines.append(
            f"{k:<16}{s['received']:>9}{f(s['gap_ms_p50']):>8}{f(s['gap_ms_p99']):>8}"
            f"{f(s['gap_ms_p999']):>8}{f(s['gap_ms_max']):>8}{s['gaps_over_3_periods']:>9}{gc}{rss:>18}"
        )
    c = res["message_costs"]
    lines.append(
        f"one target message in inverse_node (in-process, thread time, median): answered "
        f"{c['good_again_us_median']:.1f} us, refused (NaN) {c['refused_us_median']:.1f} us "
        f"(ratio {c['refused_over_good']:.2f})"
    )
    mb, ma = res["machine_before"], res["machine_after"]
    la = lambda m: "n/a" if not m.get("loadavg") else f"{m['loadavg'][0]:.2f}"  # noqa: E731
    lines.append(
        f"load average (1 min) before / after: {la(mb)} / {la(ma)} on {mb.get('cpu_count')} CPUs; goal: node "
        "p99.9 within 2 ms of the echo floor, no gap > 50 ms (quiet machine)"
    )
    return "\n".join(lines)
