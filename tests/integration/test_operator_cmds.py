"""Operator commands end to end: ``helipad up`` running, ``helipad cmd`` from another process.

A hover is a HOLD: the ibvs service keeps sending velocity commands (30 a second) and
the bridge obeys none until ``helipad cmd resume``; then the landing completes.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil
import pytest
import zenoh

from schemas import BridgeStatus, SimTruth
from services.common.procs import LOOPBACK, free_tcp_port
from services.common.runner import ZenohNode
from services.launch import client_node

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]
VEHICLE = "opcmd"


def _cmd(endpoint: str, *args: str) -> tuple[int, dict[str, Any]]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "cmd",
            *args,
            "--vehicle",
            VEHICLE,
            "--mode",
            "client",
            "--connect",
            endpoint,
            "--no-multicast-scouting",
            "--timeout",
            "10",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = proc.stdout.strip().splitlines()
    assert lines, f"helipad cmd {args} printed nothing; stderr:\n{proc.stderr[-2000:]}"
    return proc.returncode, json.loads(lines[-1])


@contextlib.contextmanager
def _watcher(endpoint: str, up: subprocess.Popen[str]) -> Any:
    """A client node of ``helipad up``'s router, once the router accepts it."""
    deadline = time.monotonic() + 30
    while True:
        assert up.poll() is None, "helipad up exited before its router came up"
        try:
            with client_node(endpoint, "watcher", VEHICLE) as node:
                yield node
            return
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


class _Watch:
    def __init__(self, node: ZenohNode) -> None:
        self._status = node.subscribe("bridge/status", BridgeStatus, depth=64)
        self._truth = node.subscribe("sim/truth", SimTruth)
        self.statuses: list[BridgeStatus] = []
        self.truth: SimTruth | None = None

    def until(self, predicate: Callable[[BridgeStatus], bool], timeout_s: float) -> BridgeStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status = self._status.recv(timeout_s=0.1)
            self.truth = self._truth.try_recv() or self.truth
            if status is not None:
                self.statuses.append(status)
                if predicate(status):
                    return status
        raise AssertionError(
            f"no such bridge/status in {timeout_s} s; last: "
            f"{self.statuses[-1] if self.statuses else None}"
        )


def _stop_up(up: subprocess.Popen[str]) -> None:
    """Stop a ``helipad up`` a failed test left running, and its services with it.

    SIGTERM first: ``up`` then stops its children. A SIGKILL alone would leave them
    flying (orphans loading the machine for the rest of the suite).
    """
    if up.poll() is not None:
        return
    children = psutil.Process(up.pid).children(recursive=True)
    up.send_signal(signal.SIGTERM)
    try:
        up.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        up.kill()
        up.communicate()
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()


def _speed_mps(truth: SimTruth | None) -> float:
    assert truth is not None
    return math.hypot(truth.drone_vx_mps, truth.drone_vy_mps)


@pytest.mark.timeout(170)
def test_helipad_cmd_hover_holds_the_drone_until_resume_then_it_lands(tmp_path: Path) -> None:
    port = free_tcp_port()
    endpoint = f"tcp/{LOOPBACK}:{port}"
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--json",
            "--seed",
            "0",
            "--timeout",
            "100",
            "--port",
            str(port),
            "--vehicle",
            VEHICLE,
            "--log-dir",
            str(tmp_path / "logs"),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with _watcher(endpoint, up) as node:
            watch = _Watch(node)
            # Flying on the controller's commands (not just taking off).
            watch.until(lambda s: s.safety_state == "obeying" and s.flying_state == "flying", 60)
            rc, out = _cmd(endpoint, "hover", "--reason", "test: hold")
            assert rc == 0 and out["acknowledged"] and out["accepted"], out
            assert out["safety_state"] == "hover_operator"
            held = watch.until(lambda s: s.last_command == "hover", 5)
            time.sleep(2.0)  # the controller keeps sending all along
            later = watch.until(lambda s: s.stamp_ns > held.stamp_ns + 1_500_000_000, 5)
            assert later.safety_state == "hover_operator", later
            assert later.commands_accepted == held.commands_accepted  # nothing obeyed...
            assert later.commands_held >= held.commands_held + 30  # ...though ~30/s came
            assert later.flying_state == "hovering"
            # Braked and holding. The simulated autopilot's brake has a slow mode of about
            # 0.8 s (the drag it cancels is its own lagged estimate), so a drone flying
            # 0.6 m/s at the command is still at ~5 cm/s 2 s later: wait for it, bounded.
            braked = watch.until(lambda s: _speed_mps(watch.truth) < 0.05, 5)
            assert braked.safety_state == "hover_operator", braked
            assert braked.commands_accepted == held.commands_accepted

            rc, status = _cmd(endpoint, "status")
            assert rc == 0 and status["schema"] == "helipad.BridgeStatus"
            assert status["safety_state"] == "hover_operator" and status["last_command"] == "hover"

            rc, out = _cmd(endpoint, "resume")
            assert rc == 0 and out["accepted"], out
            watch.until(lambda s: s.safety_state == "obeying", 10)
        stdout, stderr = up.communicate(timeout=120)
    finally:
        _stop_up(up)
    assert up.returncode == 0, f"exit {up.returncode}\n{stdout}\n{stderr[-3000:]}"
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["landed"] is True
    assert summary["bridge_status"]["commands_held"] >= 30
    assert summary["frames"] == summary["bridge_status"]["frames_published"] > 100
    assert summary["latency_ms"]["p50"] == summary["bridge_status"]["latency_p50_ms"]


@pytest.mark.timeout(60)
def test_a_take_off_after_an_emergency_is_refused_until_resume(tmp_path: Path) -> None:
    """The bridge in this process on a real Zenoh session; ``helipad cmd`` as processes."""
    import threading

    from helipad.pad import get_profile
    from services.bebop_bridge.service import Bridge, BridgeSettings
    from services.bebop_bridge.sim import SimBackend
    from services.common.zenoh_config import build_config

    endpoint = f"tcp/{LOOPBACK}:{free_tcp_port()}"
    config = build_config(mode="peer", listen=[endpoint], multicast_scouting=False, env={})
    with ZenohNode.open("bebop_bridge", VEHICLE, config) as node:
        bridge = Bridge(
            node, BridgeSettings(vehicle=VEHICLE), SimBackend(get_profile("paper"), "static", 0)
        )
        thread = threading.Thread(target=bridge.run, daemon=True)
        thread.start()
        try:
            rc, out = _cmd(endpoint, "emergency", "--reason", "test")
            assert rc == 0 and out["safety_state"] == "emergency", out
            rc, out = _cmd(endpoint, "takeoff")
            assert rc == 1 and out["acknowledged"] and not out["accepted"], out
            assert out["flying_state"] == "landed"
            rc, out = _cmd(endpoint, "resume")
            assert rc == 0 and out["safety_state"] != "emergency", out
            rc, out = _cmd(endpoint, "takeoff")
            assert rc == 0 and out["accepted"], out
            rc, status = _cmd(endpoint, "status")
            assert rc == 0 and status["last_command"] == "takeoff"
        finally:
            node.stop()
            thread.join(10)
    # helipad cmd resends every 0.5 s until acknowledged: on a loaded machine the refused
    # take-off can arrive twice before its acknowledgement does.
    assert bridge.gate.counters.takeoffs_refused >= 1


@pytest.mark.timeout(60)
def test_the_recorder_declares_its_liveliness_token_so_up_record_can_wait_for_it(
    tmp_path: Path,
) -> None:
    from services.launch import ServiceSpec, Stack, wait_alive

    with Stack(tmp_path / "logs") as stack:
        endpoint = stack.start_router("router")
        stack.start_service(
            ServiceSpec(
                "recorder",
                "services.recorder",
                ("--vehicle", VEHICLE, "--output", str(tmp_path / "run.mcap")),
            ),
            endpoint,
        )
        with client_node(endpoint, "watcher", VEHICLE) as node:
            wait_alive(node, ["recorder"], stack, timeout_s=30)  # raises if never seen
