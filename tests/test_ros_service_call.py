"""``Probe.call`` (pcr_ros.bench.harness) against a real service over DDS whose first answer is lost:
the server takes every request itself and never answers the first, as a server that had not yet
discovered the client's response reader loses its answer. A query with ``resend_after`` gets the
answer to its second request; without it the call times out (the lifecycle probes' old failure)."""

from __future__ import annotations

import threading
import time

import pytest
from test_ros_nodes import domain, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import Probe

pytestmark = pytest.mark.ros


class LosesFirstAnswer:
    """A Trigger service on its own context that drops the first request it takes and answers every
    later one with ``message = "answer <n>"`` (n counts requests from 1)."""

    def __init__(self, domain_id: int, name: str):
        from std_srvs.srv import Trigger

        self.server = Probe(domain_id, "lossy_server")
        self.srv = self.server.node.create_service(Trigger, name, lambda req, res: res)
        self.taken, self._stop = 0, threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        from std_srvs.srv import Trigger

        while not self._stop.is_set():
            got = self.srv.handle.service_take_request(Trigger.Request)
            if got is None or got[0] is None:
                time.sleep(0.005)
                continue
            self.taken += 1
            if self.taken > 1:
                self.srv.send_response(Trigger.Response(success=True, message=f"answer {self.taken}"), got[1])

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.server.close()


def test_a_query_is_sent_again_when_its_answer_was_lost(domain, probe):
    from std_srvs.srv import Trigger

    name = "/service_call/lossy"
    lossy = LosesFirstAnswer(domain, name)
    try:
        client = probe.node.create_client(Trigger, name)
        with pytest.warns(UserWarning, match="request sent again"):  # said in the test log
            res = probe.call(client, Trigger.Request(), timeout=120, resend_after=1.0)
        assert res.success and res.message == f"answer {lossy.taken}" and lossy.taken >= 2, (res, lossy.taken)
    finally:
        lossy.close()


def test_without_resend_a_lost_answer_is_a_timeout(domain, probe):
    from std_srvs.srv import Trigger

    name = "/service_call/lossy_once"
    lossy = LosesFirstAnswer(domain, name)
    try:
        client = probe.node.create_client(Trigger, name)
        with pytest.raises(TimeoutError, match="did not answer"):
            probe.call(client, Trigger.Request(), timeout=3.0)
        assert probe.spin_until(lambda: lossy.taken >= 1, 60) and lossy.taken == 1, lossy.taken
        # the next request on the same client is answered
        assert probe.call(client, Trigger.Request(), timeout=120, resend_after=10).success
    finally:
        lossy.close()
