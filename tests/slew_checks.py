"""Slew-limit checks over DDS shared by the ROS tests (not a test module).

Steps are checked against the DDS source timestamps of the publications (rclpy's MessageInfo
``source_timestamp``, taken by the publisher's rmw when the message is written): each published step
must be at most ``max_slew_rate`` x min(source-time interval + TOL_S, 1 / hold_rate_hz).

TOL_S: the node reads its clock just before it computes a step and writes it, and records the time of
a publication after the write returned; so the interval its limit uses is shorter than the interval
between the two writes, whatever delays its process between a clock read and a write (a preemption
on a loaded machine). What remains is the difference of the two clocks: source timestamps are the
writer's CLOCK_REALTIME, the node's limit runs on CLOCK_MONOTONIC (NTP slews the former by at most
500 ppm: 10 us over a 20 ms interval). TOL_S = 0.5 ms covers that with a wide margin and still catches
the defect it guards against: a full 1 / hold_rate_hz step (20 ms of slew) published 1 ms after
the previous one.

Every step is checked, the first one included: before the first command of the phase under test the
node's command writer has matched our readers (``hear_the_first_command``: its own /diagnostics count
of them) and ours has matched it; the writer's sequence numbers then prove that every publication
was heard, from its first (``Timed.heard_every_publication``), and the first command is checked
against where the node starts (``_violations(..., start=...)``).
"""

from __future__ import annotations

import math

import numpy as np

from pcr_ros.bench.harness import STARTUP_S

TOL_S = 5e-4


class Timed:
    """Messages of one topic with their DDS source timestamps, s, and publication sequence numbers."""

    def __init__(self, probe, msg_type, topic, field):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.rows = []  # (source time s, values)
        self.seqs = []  # the writer's sequence number of each row (1 = its first publication)
        self.topic = topic
        self._field = field
        self.sub = probe.node.create_subscription(
            msg_type, topic, self._on, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        )

    def _on(self, msg, info):
        self.rows.append((info["source_timestamp"] * 1e-9, np.asarray(getattr(msg, self._field), float)))
        self.seqs.append(int(info["publication_sequence_number"]))

    def __len__(self):
        return len(self.rows)

    def sort(self) -> None:
        """Rows (and their sequence numbers) in write order (source time), whatever the delivery order."""
        order = sorted(range(len(self.rows)), key=lambda i: self.rows[i][0])
        self.rows = [self.rows[i] for i in order]
        self.seqs = [self.seqs[i] for i in order]

    def heard_every_publication(self, since: int = 0) -> bool:
        """Rows ``since`` on are one writer's publications 1, 2, 3, ... with none missing: its first
        one and every one after it were heard."""
        return self.seqs[since:] == list(range(1, len(self.seqs) - since + 1))


def writers(probe, topic: str) -> set:
    """The GIDs of the writers on ``topic`` the probe has discovered (the ROS graph)."""
    return {tuple(i.endpoint_gid) for i in probe.node.get_publishers_info_by_topic(topic)}


def hear_the_first_command(
    probe, diag, timed, readers: int, since: int = 0, known=frozenset(), timeout: float = STARTUP_S
) -> None:
    """Wait until the node's writer on ``timed``'s topic has matched ``readers`` readers (the count in
    its own /diagnostics after the first ``since`` statuses: every reader of that topic in the test,
    ours among them) and our side has discovered and matched a writer there that is not in ``known``
    (the GIDs of an earlier node's): from now on every command the node publishes reaches ``timed``,
    its first one included."""
    key = timed.topic.rsplit("/", 1)[-1] + "_subscribers"  # tensions_subscribers, tension_state_...

    def matched():
        new = diag.all()[since:]
        return (
            bool(new)
            and int(new[-1][2].get(key, 0)) >= readers
            and timed.sub.get_publisher_count() >= 1
            and bool(writers(probe, timed.topic) - set(known))
        )

    assert probe.spin_until(matched, timeout), (key, readers, diag.all()[since:][-1:])


def _violations(rows, rate, hold, tol=TOL_S, start=None):
    """(interval s, step N, allowed N) of every consecutive pair whose step exceeds the limit;
    ``start``: the node's command before ``rows[0]`` (where its slew limit starts, long before: the
    first step may be one 1 / hold_rate_hz step), so that the first row's step is checked too."""
    out = []
    if start is not None:
        rows = [(-math.inf, np.asarray(start, float)), *rows]
    for (t0, a), (t1, b) in zip(rows, rows[1:]):
        dt = t1 - t0
        allowed = rate * min(max(dt, 0.0) + tol, 1.0 / hold) + 1e-9
        step = float(np.abs(b - a).max())
        if step > allowed:
            out.append((dt, step, allowed))
    return out


def _same(a, b) -> bool:
    return bool(np.allclose(a, b, atol=1e-9))


def plant_before_first_command(plant_rows, old_commands, first, t_old: float, s0: float) -> list:
    """The plant samples (source time s, tensions N) written in (``t_old``, ``s0``) that break "the
    plant carries the killed node's last command until the restarted node's first": ``t_old`` is
    when the killed node wrote its last command (``old_commands[-1]``, held), ``s0`` when the new
    node wrote its first (``first``) on tension_state. The plant takes a command when it arrives, so
    the first samples of that window may still show earlier commands of the killed node (written
    before ``t_old``, not yet applied); from the first sample that carries the held command on,
    every sample is that command or ``first`` (its plain copy, taken between the node's two writes).
    No sample of the held command in the window counts as a break (the empty list is only returned
    when it is there)."""
    held = old_commands[-1]
    window = [(t, x) for t, x in plant_rows if t_old < t < s0]
    i = next((k for k, (_, x) in enumerate(window) if _same(x, held)), None)
    if i is None:
        return window or [(t_old, None)]
    lagging = [(t, x) for t, x in window[:i] if not any(_same(x, c) for c in old_commands)]
    return lagging + [(t, x) for t, x in window[i:] if not (_same(x, held) or _same(x, first))]
