"""SimHandle's service calls: a lost reply is sent again where safe; a dead node fails at once."""

import time

import pytest
from rclpy.task import Future

from rattle_sim.ros import handle as handle_module
from rattle_sim.ros.handle import SimHandle, SimNodeError

pytestmark = pytest.mark.ros


class _Process:
    def __init__(self, returncode=None) -> None:
        self.returncode = returncode

    def poll(self):
        return self.returncode


class _Client:
    """A service client whose first ``lost`` requests get no reply (a lost response)."""

    srv_name = '/rattle_sim/reset'

    def __init__(self, lost: int) -> None:
        self.lost, self.requests = lost, 0

    def call_async(self, request) -> Future:
        self.requests += 1
        future = Future()
        if self.requests > self.lost:
            future.set_result(f'reply to request {self.requests}')
        return future


def _handle(returncode=None) -> SimHandle:
    handle = SimHandle.__new__(SimHandle)  # the call logic alone, without a node
    handle.process = _Process(returncode)
    handle.log = lambda: 'the log'
    return handle


def test_an_idempotent_request_is_sent_again_when_its_reply_is_lost(monkeypatch):
    monkeypatch.setattr(handle_module, 'RESEND_S', 0.2)
    client = _Client(lost=1)
    assert _handle()._call(client, None, 10.0, resend=True) == 'reply to request 2'
    assert client.requests == 2


def test_a_request_that_must_not_repeat_is_sent_once_and_times_out(monkeypatch):
    monkeypatch.setattr(handle_module, 'RESEND_S', 0.1)
    client = _Client(lost=1)
    with pytest.raises(SimNodeError, match='no reply within 0.5 s'):
        _handle()._call(client, None, 0.5)
    assert client.requests == 1


def test_a_node_that_exits_fails_the_call_at_once_with_its_log():
    start = time.monotonic()
    with pytest.raises(SimNodeError, match='sim_node exited with -9 before it replied:\nthe log'):
        _handle(returncode=-9)._call(_Client(lost=1), None, 600.0)
    assert time.monotonic() - start < 5.0


def test_step_is_not_among_the_requests_sent_again():
    assert 'step' not in handle_module.IDEMPOTENT
    assert {'pause', 'resume', 'reset'} <= set(handle_module.IDEMPOTENT)
