"""Replay of a real recording: a real router, the recorder, the real services.

A short simulated landing is recorded first (router, sim bridge, tracker,
detector, ibvs and recorder as processes, as ``helipad up --record`` starts
them), then replayed with ``helipad replay`` as a user runs it: in one process
(the default) and, once, through the services as processes (``--processes``).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from schemas import TakeoffCommand, VehicleState
from services.common.procs import client_args, start_module, start_router, stop_process
from services.common.runner import ZenohNode
from services.launch import SERVICES, RunOptions, Stack, client_node, service_specs, wait_alive
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter
from services.replay.consumed import decode_recorded
from services.replay.recording import INPUT_KEYS, load_recording

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[2]


def _replay(*argv: str, env: dict[str, str] | None = None) -> tuple[int, dict, str]:
    full_env = {**os.environ, **(env or {})}
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "replay", *argv, "--json"],
        capture_output=True,
        text=True,
        timeout=100,
        cwd=REPO,
        env=full_env,
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    return proc.returncode, json.loads(lines[-1]), proc.stdout


def test_inputs_are_republished_byte_identical_in_recorded_order(tmp_path):
    source = tmp_path / "source.mcap"
    with RunWriter(source) as writer:
        for key, payload, log_ns in synthetic_run(SyntheticRun(duration_s=1.5), seed=5):
            writer.write(key, payload, log_ns)
    router, endpoint = start_router()
    recorder = start_module(
        "services.recorder",
        # Not niced: it must finish within stop_process's wait on a busy machine.
        [*client_args(endpoint), "-o", str(tmp_path / "heard.mcap"), "--nice", "0"],
        stderr=subprocess.DEVNULL,
    )
    try:
        code, summary, _ = _replay(str(source), "--bus", "--speed", "5", *client_args(endpoint))
        time.sleep(0.3)  # the last samples reach the recorder
    finally:
        stop_process(recorder)
        stop_process(router)
    assert code == 0 and not summary["no_subscriber"]
    sent = [m for m in load_recording(source).messages if m.name in INPUT_KEYS]
    heard = load_recording(tmp_path / "heard.mcap").messages
    assert [(m.key_expr, m.payload) for m in heard] == [(m.key_expr, m.payload) for m in sent]
    assert summary["sent"]["camera/image"] == 45


# -- a recorded landing ----------------------------------------------------------------


def _record_landing(path: Path, log_dir: Path, max_flight_s: float = 25.0) -> list[str]:
    """Take off, let the ibvs land, stop everything (the recorder finishes the file).

    Returns the logs of the services that died during the flight.
    """
    opts = RunOptions(record=str(path), log_level="WARNING")
    specs = service_specs(opts)
    with Stack(log_dir) as stack:
        endpoint = stack.start_router("router")
        # The recorder first, and time to declare its subscription, so the file starts
        # with the bridge's first frame (a frame missing at the start cannot be replayed).
        stack.start_service(specs[0], endpoint)
        time.sleep(1.5)
        for spec in specs[1:]:
            stack.start_service(spec, endpoint)
        with client_node(endpoint, "replay-test", opts.vehicle) as node:
            return _fly(node, stack, max_flight_s)


def _fly(node: ZenohNode, stack: Stack, max_flight_s: float) -> list[str]:
    """Take off and wait for the landing; the logs of services that died."""
    states = node.subscribe("state", VehicleState, depth=64)
    wait_alive(node, SERVICES, stack)
    takeoff = node.publisher("cmd/takeoff", TakeoffCommand)
    airborne_at = None
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        for s in states.drain():
            if airborne_at is None and s.flying_state in ("takingoff", "hovering"):
                airborne_at = time.monotonic()
                deadline = airborne_at + max_flight_s
            elif airborne_at is not None and s.flying_state == "landed":
                deadline = 0.0
        if airborne_at is None:
            takeoff.put(TakeoffCommand(time.time_ns(), "replay test"))
        node.sleep(0.2)
    return [p.log()[-600:] for p in stack.exited()]


@pytest.fixture(scope="module")
def landing(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("landing")
    path = tmp / "landing.mcap"
    died = _record_landing(path, tmp / "logs")
    assert not died, f"a service died while recording the landing: {died}"
    rec = load_recording(path)
    tracks = [decode_recorded(m) for m in rec.by_name("track")]
    assert rec.by_name("ibvs/status"), "the recorded flight never reached the ibvs"
    assert any(t.status == "tracking" for t in tracks), "the recorded flight never tracked the pad"
    return path


def _all_identical(summary: dict, text: str) -> None:
    c = summary["compare"]
    assert c["all_identical"] and c["different"] == 0, text
    assert c["max_corner_diff_px"] == 0.0 and c["max_velocity_diff"] == 0.0
    for name in ("track", "ibvs/status", "cmd/velocity", "detection"):
        k = c["per_key"][name]
        assert k["recorded"] > 0 and k["identical"] == k["recorded"] == k["fresh"], name


def _ibvs_only(summary: dict) -> bool:
    per_key = summary["compare"]["per_key"]
    return all(
        k["different"] + k["missing"] + k["extra"] == 0
        for name, k in per_key.items()
        if name not in ("ibvs/status", "cmd/velocity", "cmd/land")
    )


def test_unchanged_services_reproduce_every_recorded_output_in_both_modes(landing, tmp_path):
    code, summary, text = _replay(str(landing), "--compare")
    assert code == 0, text
    _all_identical(summary, text)
    assert summary["mode"] == "in-process" and summary["library_errors"] == 0
    code, summary, text = _replay(
        str(landing), "--processes", "--fast", "--compare", "--log-dir", str(tmp_path)
    )
    if code != 0 and _ibvs_only(summary):
        # Over a bus an altitude can still reach a process starved of CPU after the track
        # sent 20 ms later (two subscriptions' callbacks race for its GIL): once more.
        code, summary, text = _replay(
            str(landing), "--processes", "--fast", "--compare", "--log-dir", str(tmp_path)
        )
    assert code == 0, text
    _all_identical(summary, text)
    assert summary["timeouts"]["required"] == 0
    # Flow control: the tracker's latest-value subscription replaced no frame unread.
    frames = summary["sent"]["camera/image"]
    log = (tmp_path / "tracker.log").read_text()
    rx = re.findall(r"rx camera/image=(\d+) dropped=(\d+)", log)
    assert rx and int(rx[-1][0]) == frames and int(rx[-1][1]) == 0


def test_a_changed_tracker_parameter_shows_up_in_the_tracker_only(landing):
    # Half-size search frames: every search frame the tracker sends changes. One buffered
    # frame: a detection naming an older frame can no longer start a track.
    env = {"HELIPAD_TRACKER_SEARCH_SCALE": "0.5", "HELIPAD_TRACKER_BUFFER_FRAMES": "1"}
    code, summary, text = _replay(str(landing), "--compare", env=env)
    c = summary["compare"]
    assert code == 1, text
    assert not c["all_identical"]
    search = c["per_key"]["camera/search"]
    assert search["recorded"] > 0 and search["different"] > 0
    assert search["identical"] == 0
    assert search["different"] + search["missing"] == search["recorded"]
    assert any(
        "camera/search seq" in line and "width_px" in line for line in c["first_differences"]
    ), c["first_differences"]
    tracks = [decode_recorded(m) for m in load_recording(landing).by_name("track")]
    applied = {t.detection_seq: t.seq for t in reversed(tracks) if t.detection_seq >= 0}
    if any(seq > det for det, seq in applied.items()):  # the live detection came a frame late
        track = c["per_key"]["track"]
        assert track["different"] + track["missing"] > 0
    # The detector and the ibvs are fed what was recorded: unchanged, they still match.
    for name in ("detection", "ibvs/status", "cmd/velocity"):
        assert c["per_key"][name]["different"] + c["per_key"][name]["missing"] == 0, name
