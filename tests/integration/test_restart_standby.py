"""The stack's warm standbys on real processes: released on a restart, replaced, a dead
one falls back to a cold start, and none outlives the stack."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from services.common.procs import free_tcp_port
from services.launch import ServiceSpec, Stack

pytestmark = pytest.mark.integration

# A tracker with a bad flag exits at once with its usage error: no router is needed.
SPEC = ServiceSpec("tracker", "services.tracker", ("--no-such-flag",))


@pytest.mark.timeout(120)
def test_a_restart_releases_the_standby_and_a_dead_one_means_a_cold_start(tmp_path: Path):
    with Stack(tmp_path) as stack:
        first = stack.start_service(SPEC, f"tcp/127.0.0.1:{free_tcp_port()}")
        standby = stack.keep_warm("tracker")
        assert stack.keep_warm("tracker") is standby  # one per service
        assert first.popen.wait(60) == 2
        second, warm = stack.restart(first)
        assert warm and second is standby and second.popen.wait(60) == 2
        replacement = stack.standbys["tracker"]
        assert replacement is not standby and replacement.popen.poll() is None
        replacement.popen.send_signal(signal.SIGKILL)
        replacement.popen.wait(10)
        third, warm = stack.restart(second)
        assert not warm and third.popen is not replacement.popen  # started cold
        assert third.popen.wait(60) == 2
        spawned = [first, second, third, *stack.standbys.values()]
        assert "--no-such-flag" in third.log()
    assert all(p.popen.poll() is not None for p in spawned), "a process outlived the stack"
    assert stack.standbys == {}
