"""Process lifecycle over real Zenoh: liveliness, SIGTERM, clean exits, no leftovers."""

from __future__ import annotations

import signal
import time

import pytest

from services.common.procs import free_tcp_port, wait_for_tcp
from tests.integration.conftest import start_echo, wait_until

pytestmark = pytest.mark.integration


def test_sigterm_ends_a_service_within_1s_and_its_token_disappears(processes, router, open_node):
    vehicle = "life"
    echo = start_echo(processes, router, vehicle)
    watcher = open_node("watcher", vehicle)
    seen: list[tuple[float, bool]] = []
    alive = watcher.watch_alive("echo", on_change=lambda a: seen.append((time.monotonic(), a)))
    assert wait_until(lambda: alive.alive, 10.0), "echo's liveliness token never appeared"

    t0 = time.monotonic()
    echo.popen.send_signal(signal.SIGTERM)
    code = echo.popen.wait(timeout=5.0)
    exited_s = time.monotonic() - t0
    assert wait_until(lambda: not alive.alive, 2.0), "token still there after SIGTERM"
    gone_s = seen[-1][0] - t0

    assert code == 0
    assert exited_s < 1.0, f"exited {exited_s:.3f} s after SIGTERM"
    assert gone_s < 1.0, f"token DELETE seen {gone_s:.3f} s after SIGTERM"
    assert [a for _, a in seen] == [True, False]


def test_sigint_ends_a_service_cleanly_too(processes, router, open_node):
    echo = start_echo(processes, router, "life2")
    watcher = open_node("watcher", "life2")
    alive = watcher.watch_alive("echo")
    assert wait_until(lambda: alive.alive, 10.0)
    echo.popen.send_signal(signal.SIGINT)
    assert echo.popen.wait(timeout=5.0) == 0
    assert "echo stopping (SIGINT)" in echo.log()


def test_router_exits_cleanly_on_sigterm_and_logs_its_clients(processes, router, open_node):
    node = open_node("tester", "life3")
    assert node.ok()
    assert router.proc.terminate() == 0
    log = router.proc.log()
    assert "listening on" in log
    assert "client" in log and "connected" in log


def test_a_service_without_a_router_fails_fast_with_a_clear_error(processes):
    port = free_tcp_port()  # nobody listens there
    proc = processes.start(
        "echo",
        [
            "-m",
            "services.common.echo",
            "--mode",
            "client",
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--no-multicast-scouting",
        ],
    )
    assert proc.popen.wait(timeout=10.0) == 1
    assert "Zenoh session failed" in proc.log()


def test_helipad_router_command_runs_a_router_and_stops_on_sigterm(processes):
    port = free_tcp_port()
    proc = processes.start(
        "cli-router",
        [
            "-m",
            "services.cli",
            "router",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--no-multicast-scouting",
        ],
    )
    wait_for_tcp(port, proc.popen, 10.0)
    assert proc.terminate() == 0
    assert f'listening on ["tcp/127.0.0.1:{port}"]' in proc.log()


def test_router_rejects_bad_flags_with_exit_code_2(processes):
    bad_endpoint = processes.start("r1", ["-m", "services.router", "--listen", "tcp/localhost"])
    wrong_mode = processes.start("r2", ["-m", "services.router", "--mode", "client"])
    assert bad_endpoint.popen.wait(timeout=10.0) == 2
    assert wrong_mode.popen.wait(timeout=10.0) == 2
    assert "--listen: malformed endpoint" in bad_endpoint.log()
    assert "router mode" in wrong_mode.log()
