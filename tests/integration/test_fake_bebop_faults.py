"""The fake Bebop killed mid-flight and restarted; the command line against it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk.client import (
    BebopClient,
    ClientConfig,
    Connected,
    ConnectionLost,
)
from services.cli import main as cli_main
from services.fake_bebop import FakeBebop, FakeConfig

pytestmark = pytest.mark.integration


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def next_event(client: BebopClient, kind: type, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ev = client.get_event(0.1)
        if isinstance(ev, kind):
            return ev
    return None


def start_fake_process(port: int) -> subprocess.Popen:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.fake_bebop",
            "--discovery-port",
            str(port),
            "--test-pattern",
            "--no-video",
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
    )
    assert proc.stdout is not None
    ready = json.loads(proc.stdout.readline())
    assert ready["discovery_port"] == port
    return proc


def test_fake_killed_mid_flight_then_restarted_reconnects_without_a_stale_command():
    port = free_tcp_port()
    proc = start_fake_process(port)
    client = BebopClient(
        ClientConfig(
            host="127.0.0.1",
            discovery_port=port,
            loss_timeout_s=0.8,
            reconnect_interval_s=0.2,
            handshake_timeout_s=1.0,
        )
    )
    try:
        client.connect()
        assert client.takeoff().wait(2.0)
        assert client.set_pcmd(1, 0, 30, 0, 20)  # flying forward and up
        time.sleep(0.5)

        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
        lost = next_event(client, ConnectionLost, 3.0)
        assert lost is not None and lost.silence_s >= 0.8
        assert not client.connected
        sent = client.stats().pcmd_sent
        time.sleep(0.4)
        assert client.stats().pcmd_sent == sent  # stopped sending
        assert not client.set_pcmd(1, 0, 30, 0, 20)  # refused while disconnected
        assert client.stats().losses == 1

        with FakeBebop(FakeConfig(discovery_port=port, video=False, render=False)) as fake:
            connected = next_event(client, Connected, 5.0)
            assert connected is not None and connected.reconnect
            assert client.connected and client.stats().reconnects == 1
            time.sleep(0.5)
            first = list(fake.pcmds)
            assert len(first) >= 5
            # Hover only: nothing given before the loss is replayed.
            assert all((p.flag, p.roll, p.pitch, p.yaw, p.gaz) == (0, 0, 0, 0, 0) for p in first)
            assert client.set_pcmd(1, 0, -10, 0, 0)
            time.sleep(0.3)
            assert fake.pcmds[-1].pitch == -10
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def run_cli(argv: list[str], capsys) -> tuple[int, dict]:
    code = cli_main(argv)
    out = capsys.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1])


def test_cli_status_prints_battery_and_flying_state(capsys):
    with FakeBebop(FakeConfig(video=False, render=False)) as fake:
        code, result = run_cli(
            ["bebop", "status", "--ip", "127.0.0.1", "--discovery-port", str(fake.discovery_port)],
            capsys,
        )
    assert code == 0
    assert result["ok"] and result["flying_state"] == "landed"
    assert result["battery_percent"] == 100


def test_cli_emergency_cuts_the_motors_and_reports_the_ack(capsys):
    with FakeBebop(FakeConfig(video=False, render=False)) as fake:
        with BebopClient(ClientConfig(host="127.0.0.1", discovery_port=fake.discovery_port)) as c:
            assert c.takeoff().wait(2.0)
        code, result = run_cli(
            [
                "bebop",
                "emergency",
                "--ip",
                "127.0.0.1",
                "--discovery-port",
                str(fake.discovery_port),
            ],
            capsys,
        )
        assert fake.vehicle.flying_state is cmds.FlyingState.EMERGENCY
        assert cmds.EMERGENCY.name in fake.commands
    assert code == 0 and result["acked"] is True


def test_cli_emergency_with_no_drone_fails_clearly(capsys):
    code, result = run_cli(
        [
            "bebop",
            "emergency",
            "--ip",
            "127.0.0.1",
            "--discovery-port",
            str(free_tcp_port()),
            "--timeout",
            "0.5",
        ],
        capsys,
    )
    assert code == 1 and result["ok"] is False and "failed" in result["error"]


def test_cli_rejects_a_bad_port(capsys):
    code, result = run_cli(["bebop", "status", "--discovery-port", "70000"], capsys)
    assert code == 1 and "discovery-port" in result["error"]
