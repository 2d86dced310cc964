"""``helipad up`` end to end: real router, every service a real process, a simulated landing."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

REPO = Path(__file__).resolve().parents[2]


def _up(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "services.cli", "up", "--log-dir", str(tmp_path / "logs"), *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def check_landed_on_the_pad(summary: dict) -> None:
    """What a ``helipad up --json`` summary of a simulated landing must say."""
    assert summary["landed"] is True
    assert summary["pos_err_m"] < 0.10
    assert summary["yaw_err_deg"] < 5.0
    assert summary["frames"] > 100
    assert summary["latency_ms"]["p50"] is not None and summary["latency_ms"]["p50"] > 0
    assert set(summary) >= {
        "landed",
        "pos_err_m",
        "yaw_err_deg",
        "time_s",
        "frames",
        "latency_ms",
        "dropped",
        "record",
    }


@pytest.mark.timeout(150)
def test_helipad_up_lands_the_simulated_drone_on_the_pad(tmp_path: Path) -> None:
    # Seed 3 lands in test_viz_live.py, with the live view on and these same checks.
    proc = _up(tmp_path, "--json", "--seed", "0", "--timeout", "60")
    out, err = proc.communicate(timeout=140)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{out}\n{err[-3000:]}"
    check_landed_on_the_pad(json.loads(out.strip().splitlines()[-1]))


@pytest.mark.timeout(90)
def test_sigterm_to_helipad_up_stops_every_process_it_started(tmp_path: Path) -> None:
    proc = _up(tmp_path, "--json", "--timeout", "60")
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 40
    children: list[psutil.Process] = []
    log = tmp_path / "logs" / "bebop_bridge.log"
    # Wait for the router and the four services, and for the bridge to be running.
    while time.monotonic() < deadline:
        children = parent.children(recursive=True)
        if len(children) >= 5 and log.exists() and "take-off" in log.read_text():
            break
        time.sleep(0.2)
    assert len(children) >= 5, f"only {len(children)} children started"
    proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=40)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("helipad up did not exit within 40 s of SIGTERM")
    _, alive = psutil.wait_procs(children, timeout=5)
    assert not alive, f"left behind: {[p.pid for p in alive]}"
    assert proc.returncode == 130
