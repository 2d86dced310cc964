"""The bridge over the real simulator backend, driven by the in-memory node's clock."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest

from helipad.pad import get_profile
from schemas import (
    EmergencyCommand,
    HoverCommand,
    Message,
    ResumeCommand,
    SimTruth,
    TakeoffCommand,
    VelocityCommand,
)
from services.bebop_bridge.service import Bridge, BridgeSettings, latency_summary
from services.bebop_bridge.sim import SimBackend
from services.common.testing import FakeNode
from tests.timing import SteppedClock


def _bridge(node: FakeNode, **kw: object) -> Bridge:
    settings = BridgeSettings(**kw)  # type: ignore[arg-type]
    # Stamps anchored at 0 on the node's scripted clock: stamp = scripted time.
    backend = SimBackend(
        get_profile("paper"),
        "static",
        0,
        monotonic_ns=lambda: round(node.now_s() * 1e9),
        epoch_ns=lambda: 0,
    )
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
    assert len(frames) == 31  # 30 fps over 1 s of scripted time, both ends
    assert [f.seq for f in frames] == list(range(len(frames)))
    stamps = [f.stamp_ns for f in frames]
    assert all(round((b - a) / 1e6) == 33 for a, b in itertools.pairwise(stamps))
    altitude_ms = [round(a.stamp_ns / 1e6) for a in node.published("altitude")]
    assert altitude_ms == [0, 200, 400, 600, 800, 1000]  # 5 Hz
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


def test_latency_from_availability_counts_only_commands_on_a_published_frame() -> None:
    node = FakeNode("bebop_bridge")
    _advance(node, 0.2)
    # On frame 3 (captured and published at 0.1 s: no render time on the scripted clock),
    # received at 0.2 s; then one stamped at no frame's instant (an altitude's).
    node.feed("cmd/velocity", VelocityCommand(100_000_000, 0, 0.1, 0.0, 0.0, 0.0))
    node.feed("cmd/velocity", VelocityCommand(150_000_000, 1, 0.1, 0.0, 0.0, 0.0))
    _advance(node, 0.1)
    bridge = _bridge(node, require_ibvs=False)
    bridge.run()
    assert latency_summary(bridge.latency_ms)["n"] == 2
    available = bridge.stats()["latency_available_ms"]
    assert available["n"] == 1
    assert abs(float(available["p50"] or 0) - 100.0) < 1e-6


def test_latency_summary_of_nothing_is_empty() -> None:
    assert latency_summary([]) == {"p50": None, "p95": None, "p99": None, "n": 0}


# -- operator commands: hold, resume, emergency; bridge/status ---------------------------


class _Script:
    """Builds a FakeNode script while keeping its scripted time."""

    def __init__(self, node: FakeNode) -> None:
        self.node, self.t_s = node, 0.0

    def idle(self, seconds: float, step_s: float = 1 / 60) -> None:
        for _ in range(round(seconds / step_s)):
            self.node.advance(step_s)
            self.t_s += step_s

    def fly_forward(self, seconds: float, vx_mps: float = 0.5) -> None:
        """The controller at 30 Hz: commands stamped with the (scripted) frame time."""
        for _ in range(round(seconds * 30)):
            stamp = round(self.t_s * 1e9)
            self.node.feed(
                "cmd/velocity", VelocityCommand(stamp, stamp // 33_000_000, vx_mps, 0.0, 0.0, 0.0)
            )
            self.idle(1 / 30, 1 / 30)

    def send(self, name: str, msg: Message) -> int:
        self.node.feed(name, msg)
        return round(self.t_s * 1e9)


def _speed_mps(truth: SimTruth) -> float:
    return math.hypot(truth.drone_vx_mps, truth.drone_vy_mps)


def _truth_between(node: FakeNode, t0_s: float, t1_s: float) -> list[SimTruth]:
    return [m for m in node.published("sim/truth") if t0_s * 1e9 <= m.stamp_ns <= t1_s * 1e9]


def test_operator_hover_holds_the_drone_against_velocity_commands_until_resume() -> None:
    node = FakeNode("bebop_bridge")
    node.set_alive("ibvs", True)
    script = _Script(node)
    script.idle(0.1)
    script.send("cmd/takeoff", TakeoffCommand(1, "test"))
    script.idle(3.0)  # climbs, then hovers
    hover_at = script.t_s
    script.send("cmd/hover", HoverCommand(2, "operator"))
    script.fly_forward(2.0)  # 60 commands, none obeyed
    resume_at = script.t_s
    script.send("cmd/resume", ResumeCommand(3, "operator"))
    script.fly_forward(2.0)
    bridge = _bridge(node)
    bridge.run()

    held = _truth_between(node, hover_at + 0.5, resume_at)
    assert held and max(_speed_mps(m) for m in held) < 0.02  # PCMD hover, not vx 0.5
    flown = _truth_between(node, resume_at + 1.5, resume_at + 2.0)
    assert flown and min(_speed_mps(m) for m in flown) > 0.25
    stats = bridge.stats()
    assert 58 <= stats["commands_held"] <= 61 and stats["commands_rejected"] == 0
    assert 58 <= stats["commands_accepted"] <= 61
    by_cmd = {s.last_command: s for s in node.published("bridge/status")}
    assert by_cmd["hover"].safety_state == "hover_operator"
    assert by_cmd["hover"].last_command_stamp_ns == 2 and by_cmd["hover"].last_command_accepted
    statuses = node.published("bridge/status")
    during = [s for s in statuses if hover_at + 0.1 < s.stamp_ns * 1e-9 < resume_at]
    assert during and all(s.safety_state == "hover_operator" for s in during)
    assert statuses[-1].safety_state == "obeying" and statuses[-1].last_command == "resume"


def test_emergency_cuts_the_drone_down_and_refuses_take_off_until_resume() -> None:
    node = FakeNode("bebop_bridge")
    node.set_alive("ibvs", True)
    script = _Script(node)
    script.idle(0.1)
    script.send("cmd/takeoff", TakeoffCommand(1, "test"))
    script.idle(1.5)
    script.send("cmd/emergency", EmergencyCommand(2, "operator"))
    script.idle(0.5)
    script.send("cmd/takeoff", TakeoffCommand(3, "again"))
    script.idle(0.5)
    refused_until = script.t_s
    script.send("cmd/resume", ResumeCommand(4, "clear"))
    script.send("cmd/takeoff", TakeoffCommand(5, "after resume"))
    script.idle(0.5)
    _bridge(node).run()

    statuses = node.published("bridge/status")
    emergency = next(s for s in statuses if s.last_command == "emergency")
    assert emergency.safety_state == "emergency" and emergency.last_command_accepted
    refused = next(s for s in statuses if s.last_command_stamp_ns == 3)
    assert refused.last_command == "takeoff" and not refused.last_command_accepted
    assert refused.flying_state == "landed" and refused.safety_state == "emergency"
    states = [(m.stamp_ns * 1e-9, m.flying_state) for m in node.published("state")]
    assert all(fs == "landed" for t, fs in states if 1.7 < t <= refused_until)
    assert states[-1][1] == "takingoff"  # the take-off after the resume is carried out
    truth = _truth_between(node, 1.7, refused_until)
    assert truth and max(m.drone_z_m for m in truth) < 0.2  # down at once, stays down


def test_bridge_status_comes_once_a_second_and_at_once_after_a_command() -> None:
    node = FakeNode("bebop_bridge")
    script = _Script(node)
    script.idle(2.5)
    sent_ns = script.send("cmd/hover", HoverCommand(7, "operator"))
    script.idle(1.0)
    _bridge(node).run()
    statuses = node.published("bridge/status")
    periodic = [s.stamp_ns * 1e-9 for s in statuses if s.last_command == "none"]
    assert [round(t, 2) for t in periodic] == [0.0, 1.0, 2.0]
    ack = next(s for s in statuses if s.last_command == "hover")
    assert 0 <= ack.stamp_ns - sent_ns < 50_000_000  # within one loop turn
    assert ack.backend == "sim" and ack.connected and ack.frames_published > 60
    assert statuses[-1].frames_published == len(node.published("camera/image"))


def test_sim_frames_are_stamped_at_capture_so_latency_is_capture_to_command() -> None:
    # Every read of the clock moves it on by 4 ms: the render, between two reads, takes time.
    clock = SteppedClock(per_read_s=0.004)
    backend = SimBackend(
        get_profile("paper"), "static", 0, monotonic_ns=clock.ns, epoch_ns=lambda: 0
    )
    backend.start()
    mono0_s = clock.t_s  # start() read the clock once: time 0 of the stamps
    try:
        frames = []
        for k in range(5):
            clock.t_s = mono0_s + k * backend.frame_period_s  # frame k is due now
            tel = backend.poll()
            frames += [(k, f, backend.clock_ns()) for f in tel.frames]
            assert [t.stamp_ns for t in tel.truth] == [f.stamp_ns for f in tel.frames]
    finally:
        backend.stop()
    assert [k for k, _, _ in frames] == [0, 1, 2, 3, 4] and len(backend.render_ms) == 5
    for (k, frame, out_ns), render_ms in zip(frames, backend.render_ms, strict=True):
        due_ns = round(k * backend.frame_period_s * 1e9)
        # Stamped at the instant the picture shows; out once rendered, so a latency
        # measured from the stamp holds the render time.
        assert frame.stamp_ns == due_ns
        assert render_ms > 0 and out_ns - frame.stamp_ns >= render_ms * 1e6


def test_bridge_settings_carry_the_bebop_address_and_reject_bad_ones() -> None:
    default = BridgeSettings()
    assert (default.ip, default.discovery_port) == ("192.168.42.1", 44444)
    assert BridgeSettings(ip="127.0.0.1", discovery_port=5555).discovery_port == 5555
    for kw in ({"discovery_port": 0}, {"discovery_port": 70000}, {"ip": ""}, {"ip": "a b"}):
        with pytest.raises(ValueError):
            BridgeSettings(**kw)
