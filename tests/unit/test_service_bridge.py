"""The bridge over the real simulator backend, driven by the in-memory node's clock."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from helipad.pad import get_profile
from schemas import TakeoffCommand, VelocityCommand
from services.bebop_bridge.service import Bridge, BridgeSettings, latency_summary
from services.bebop_bridge.sim import SimBackend
from services.common.testing import FakeNode


def _bridge(node: FakeNode, **kw: object) -> Bridge:
    settings = BridgeSettings(**kw)  # type: ignore[arg-type]
    # Stamps anchored at 0 on the node's scripted clock: stamp = scripted time.
    backend = SimBackend(get_profile("paper"), "static", 0,
                         monotonic_ns=lambda: round(node.now_s() * 1e9), epoch_ns=lambda: 0)
    return Bridge(node, settings, backend)


def _advance(node: FakeNode, seconds: float, step_s: float = 1 / 60) -> None:
    for _ in range(round(seconds / step_s)):
        node.advance(step_s)


def test_bridge_streams_frames_altitude_and_state_at_their_rates_and_takes_off(tmp_path) -> None:
    node = FakeNode("bebop_bridge")
    _advance(node, 0.5)
    node.feed("cmd/takeoff", TakeoffCommand(0, "test"))
    _advance(node, 0.5)
    stats = tmp_path / "stats.json"
    bridge = _bridge(node, stats_file=str(stats))
    bridge.run()
    frames = node.published("camera/image")
    assert 27 <= len(frames) <= 32  # 30 fps over 1 s of scripted time
    assert [f.seq for f in frames] == list(range(len(frames)))
    stamps = [f.stamp_ns for f in frames]
    assert all(round((b - a) / 1e6) == 33 for a, b in itertools.pairwise(stamps))
    assert 4 <= len(node.published("altitude")) <= 6  # 5 Hz
    assert len(node.published("sim/truth")) == len(frames)
    states = [s.flying_state for s in node.published("state")]
    assert states[0] == "landed" and "takingoff" in states
    assert node.published("camera/info")[0].width_px == 856
    assert json.loads(Path(stats).read_text())["frames_published"] == len(frames)


def test_garbage_commands_are_counted_never_obeyed(tmp_path) -> None:
    node = FakeNode("bebop_bridge")
    node.feed("cmd/velocity", b"\xc1")
    node.feed("cmd/land", b"\x92\x01\x02")
    node.feed("cmd/takeoff", b"")
    _advance(node, 0.3)
    bridge = _bridge(node)
    bridge.run()
    counters = node.counters()
    assert counters["cmd/velocity"].undecodable == 1
    assert counters["cmd/land"].undecodable == 1
    assert counters["cmd/takeoff"].undecodable == 1
    assert all(s.flying_state == "landed" for s in node.published("state"))
    assert bridge.stats()["commands_accepted"] == 0


def test_velocity_latency_is_measured_on_the_frame_clock() -> None:
    node = FakeNode("bebop_bridge")
    _advance(node, 0.2)
    # Computed from the frame captured at 0 s and received at 0.2 s: 200 ms.
    node.feed("cmd/velocity", VelocityCommand(0, 0, 0.1, 0.0, 0.0, 0.0))
    _advance(node, 0.1)
    bridge = _bridge(node, require_ibvs=False)
    bridge.run()
    summary = latency_summary(bridge.latency_ms)
    assert summary["n"] == 1
    assert abs(float(summary["p50"] or 0) - 200.0) < 1e-6


def test_latency_summary_of_nothing_is_empty() -> None:
    assert latency_summary([]) == {"p50": None, "p95": None, "p99": None, "n": 0}
