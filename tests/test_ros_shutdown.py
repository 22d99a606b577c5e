"""Ctrl-C / SIGTERM at the two moments a user meets them after an install (issue 21), each with the
installed node executable in its own process:

- during the first start's kernel compile (an empty numba cache): the process ends at once with one
  line and exit code 0, no traceback, and leaves a cache that numba loads back (what was compiled
  stays compiled, the next start goes on from there);
- while inverse_node is busy logging (a stream of parameter changes, each logged): no log line is lost
  to a context that the signal shut down ("Failed to publish log message to rosout").
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_ros_nodes import domain, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.process]

ROSOUT_FAILURE = "Failed to publish log message to rosout"

# numba's own loader on every kernel its index lists (the index maps a signature to the file of its
# machine code): ``Cache.load_overload`` is what a dispatcher calls before it would compile
_LOAD_CACHE = r"""
import importlib, json
from pcr_core import warmup

for path in warmup.kernel_sources():
    rel = path.relative_to(warmup.PACKAGE_DIR.parent).with_suffix("")
    importlib.import_module(".".join(rel.parts))
indexed, loaded, failed = 0, 0, []
for d in warmup.dispatchers():
    for key in d._cache._cache_file._load_index():
        indexed += 1
        try:
            cres = d._cache.load_overload(key[0], d.targetctx)
        except Exception as exc:
            cres = None
            failed.append(f"{d.py_func.__qualname__}: {type(exc).__name__}: {exc}")
        if cres is not None and callable(cres.entry_point):
            loaded += 1
        elif not failed or not failed[-1].startswith(d.py_func.__qualname__):
            failed.append(f"{d.py_func.__qualname__}{key[0]}: not loaded")
print(json.dumps({"indexed": indexed, "loaded": loaded, "failed": failed}))
"""


def _cache_files(cache: Path) -> list[Path]:
    return sorted(p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc"))


def _wait(predicate, timeout: float, node: NodeProcess) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and node.alive and not predicate():
        time.sleep(0.05)
    return predicate()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_the_first_start_compile_ends_in_one_line_and_keeps_the_cache(domain, tmp_path, sig):
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    env = {"NUMBA_CACHE_DIR": str(cache), "PCR_WARMUP_STAMP": str(tmp_path / "stamp")}
    node = NodeProcess("inverse_node", domain, namespace="/compile_sig", env=env)
    try:
        # mid-compile: the progress has begun and numba has written its first kernels
        assert _wait(lambda: "[1/" in node.log and _cache_files(cache), 600, node), node.log
        time.sleep(2.0)
        assert node.alive and "kernels compiled" not in node.log, node.log
        node.proc.send_signal(sig)
        rc = node.proc.wait(timeout=60)
    finally:
        node.stop()
    log = node.log
    assert rc == 0, log
    assert "Traceback" not in log and "Exception ignored" not in log, log
    said = [ln for ln in log.splitlines() if "during the kernel compile" in ln]
    assert said == [
        f"inverse_node: {sig.name} during the kernel compile: stopped; the kernels compiled so far stay "
        "cached, the next start compiles the rest"
    ], log
    assert not (tmp_path / "stamp").exists()  # not marked compiled: the next start compiles the rest

    # numba loads every kernel its index lists back from the files left behind
    out = subprocess.run(
        [sys.executable, "-c", _LOAD_CACHE],
        env={**ros_env(domain), **env},
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["indexed"] >= 1 and result["failed"] == [], result
    assert result["loaded"] == result["indexed"], result

    # the next start goes on from that cache (it compiles the rest, and can be stopped again)
    kept = {p.name for p in _cache_files(cache) if p.suffix == ".nbi"}
    again = NodeProcess("inverse_node", domain, namespace="/compile_sig", env=env)
    try:
        assert _wait(lambda: "[1/" in again.log, 600, again), again.log
        again.proc.send_signal(sig)
        rc = again.proc.wait(timeout=60)
    finally:
        again.stop()
    assert rc == 0 and "Traceback" not in again.log, again.log
    assert kept <= {p.name for p in _cache_files(cache) if p.suffix == ".nbi"}


def test_sigint_while_inverse_node_logs_loses_no_line_to_rosout(domain, probe):  # noqa: F811
    """Parameter changes at a steady rate, each logged by the node ("parameters set: ..."); SIGINT in
    the middle of them, several times: every line the node writes after the signal still has its
    context (the executor stops first, the context is shut down last)."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    for trial in range(4):
        ns = f"/shutdown_log{trial}"
        node = NodeProcess("inverse_node", domain, namespace=ns)
        client = probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")
        try:
            assert _wait(lambda: "ready" in node.log, 300, node), node.log
            assert client.wait_for_service(timeout_sec=60), node.log
            answered = []

            def request(i):
                value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5 + 0.001 * i)
                req = SetParameters.Request(parameters=[Parameter(name="command_timeout", value=value)])
                client.call_async(req).add_done_callback(lambda f: answered.append(f.result()))

            sent = [0]

            def step():
                if sent[0] - len(answered) < 4:  # a few requests in flight
                    request(sent[0])
                    sent[0] += 1

            assert probe.spin_until(lambda: len(answered) >= 20 + 10 * trial, 120, step), node.log
            for _ in range(5):  # more requests in flight while the signal lands
                step()
            node.proc.send_signal(signal.SIGINT)
            rc = node.proc.wait(timeout=60)
        finally:
            probe.node.destroy_client(client)
            node.stop()
        log = node.log
        assert rc == 0, log
        assert "parameters set: command_timeout" in log, log
        assert ROSOUT_FAILURE not in log and "Traceback" not in log, f"trial {trial}:\n{log}"
