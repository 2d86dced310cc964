"""The bebop backend against a real BebopClient talking to an in-process fake Bebop 2.

Everything on loopback with free ports; the fake flies the simulator and streams a
cheap test pattern (no scene rendering), so each test takes a second or two. Tests wait
for what the drone reports (a state, a number of reports), never for a span of wall
time, and assert no rates: the schedules are tested on stepped time
(``test_pcmd_schedule``, ``test_arsdk_video``), the wall-clock rates in
``tests/integration/test_fake_bebop.py``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from helipad.pcmd import HOVER, Pcmd, PcmdLimits
from schemas.messages import ALTITUDE_SOURCES, FLYING_STATES
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.backend import AltitudeReading, Telemetry
from services.bebop_bridge.bebop import (
    FLYING_STATES as BEBOP_STATES,
)
from services.bebop_bridge.bebop import (
    BebopBackend,
    BebopOptions,
    options_from_settings,
)
from services.bebop_bridge.service import BridgeSettings
from services.common.procs import free_tcp_port
from services.fake_bebop import FakeBebop, FakeConfig
from services.fake_bebop.drone import Scene
from tests.timing import wait_for

pytestmark = pytest.mark.timeout(30)


@pytest.fixture
def fake() -> Iterator[FakeBebop]:
    with FakeBebop(FakeConfig(render=False, scene=Scene(start_yaw_rad=1.0))) as f:
        yield f


@pytest.fixture
def backend(fake: FakeBebop) -> Iterator[BebopBackend]:
    b = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port))
    b.start()
    try:
        yield b
    finally:
        b.stop()


def poll_until(
    backend: BebopBackend,
    predicate: Callable[[Telemetry], bool],
    what: str,
    timeout_s: float = 10.0,
) -> Telemetry:
    """Poll like the bridge does (every 10 ms) until ``predicate(telemetry)``.

    Fails naming ``what`` after a generous ``timeout_s``.
    """

    def once() -> Telemetry | None:
        tel = backend.poll()
        return tel if predicate(tel) else None

    return wait_for(once, what, timeout_s)


def test_start_sets_the_limits_the_pcmd_mapping_assumes_camera_down_and_video(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    lim, asked = fake.vehicle.limits(), PcmdLimits()
    assert lim.max_tilt_rad == pytest.approx(asked.max_tilt_rad)
    assert lim.max_vertical_speed_mps == pytest.approx(asked.max_vertical_speed_mps)
    assert lim.max_yaw_rate_radps == pytest.approx(asked.max_yaw_rate_radps)
    assert cmds.CAMERA_ORIENTATION_V2.name in fake.commands
    assert fake.video_enabled
    reported = {"max_tilt_deg", "max_rotation_speed_dps"}  # may arrive after the flying state
    tel = poll_until(
        backend,
        lambda t: t.flying_state != "unknown" and reported <= backend.drone_settings.keys(),
        "a flying state and the drone's settings reports",
    )
    assert tel.connected and tel.flying_state == "landed"
    assert backend.camera_tilt_deg == pytest.approx(-90.0)  # reported back by the drone
    # The drone's own reports of its settings came back and were recorded.
    assert backend.drone_settings["max_tilt_deg"] == pytest.approx(15.0)
    assert backend.drone_settings["max_rotation_speed_dps"] == pytest.approx(100.0)


def test_custom_limits_reach_the_drone() -> None:
    limits = PcmdLimits(math.radians(20.0), 1.5, math.radians(60.0))
    with FakeBebop(FakeConfig(render=False, video=False)) as fake:
        b = BebopBackend(
            BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port, limits=limits)
        )
        b.start()
        b.stop()
        got = fake.vehicle.limits()
    assert math.degrees(got.max_tilt_rad) == pytest.approx(20.0)
    assert got.max_vertical_speed_mps == pytest.approx(1.5)
    assert math.degrees(got.max_yaw_rate_radps) == pytest.approx(60.0)


def test_altitude_is_the_camera_height_like_the_sim_backend(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    gear_m = fake.vehicle.world.drone.params.gear_height_m
    on_ground = poll_until(backend, lambda t: bool(t.altitudes), "an altitude report")
    # Standing: AltitudeChanged says 0; the backend says the camera height, as sim does.
    assert on_ground.altitudes[-1].z_m == pytest.approx(gear_m)
    backend.takeoff()
    readings: list[tuple[AltitudeReading, float, str]] = []

    def climbed_and_hovering(tel: Telemetry) -> bool:
        for alt in tel.altitudes:
            true_z = float(fake.vehicle.world.drone.state.position_m[2])
            readings.append((alt, true_z, tel.flying_state))
        # 15 reports: 3 s of the fake's flight (one report every 10 physics steps).
        return len(readings) >= 15 and all(st == "hovering" for *_, st in readings[-3:])

    poll_until(backend, climbed_and_hovering, "15 altitude reports, the last 3 hovering")
    for alt, true_z, _ in readings[-3:]:
        # Hovering: the simulator's camera height, read a few ms after the report.
        assert alt.z_m == pytest.approx(true_z, abs=0.02)
        assert alt.source == "fused" and alt.source in ALTITUDE_SOURCES
    assert readings[-1][0].z_m > 0.5
    seqs = [a.seq for a, *_ in readings]
    stamps = [a.stamp_ns for a, *_ in readings]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert stamps == sorted(stamps) and stamps[-1] <= backend.clock_ns()


def test_speed_is_reported_in_body_axes_whatever_the_heading(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    poll_until(backend, lambda t: t.flying_state == "hovering", "hovering after take-off")
    speeds: list[tuple[np.ndarray, np.ndarray]] = []

    def flown_forward(tel: Telemetry) -> bool:
        backend.send_pcmd(Pcmd(1, 0, 40, 0, 0))  # nose down: forward
        if tel.speed_body_mps is not None:
            speeds.append((tel.speed_body_mps, fake.vehicle.world.drone.velocity_body_xy()))
        return len(speeds) >= 10  # 2 s of the fake's flight: near its top speed

    poll_until(backend, flown_forward, "10 speed reports while flying forward")
    measured, truth = speeds[-1]
    # Heading 1 rad: in the world the drone moves north-west, in the body straight ahead.
    world_v = fake.vehicle.world.drone.state.velocity_mps
    assert abs(world_v[1]) > 0.3 * abs(world_v[0])
    assert measured[0] > 0.3 and abs(measured[1]) < 0.05 * measured[0]
    assert np.allclose(measured, truth, atol=0.1)


def test_pcmd_passes_through_unchanged_and_hover_follows(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    poll_until(backend, lambda t: t.flying_state == "hovering", "hovering after take-off")
    sent = (1, -7, 23, 11, -5)
    start = len(fake.pcmds)

    def on_the_wire() -> list[tuple[int, ...]]:
        return [(p.flag, p.roll, p.pitch, p.yaw, p.gaz) for p in list(fake.pcmds)[start:]]

    def twenty_received() -> bool:
        backend.poll()
        backend.send_pcmd(Pcmd(*sent))  # the bridge refreshes its value every turn
        return on_the_wire().count(sent) >= 20

    wait_for(twenty_received, "20 PCMDs received by the fake")
    received = on_the_wire()
    # From the first one on, every PCMD carries the value as sent (none went stale).
    assert set(received[received.index(sent) :]) == {sent}
    backend.send_pcmd(HOVER)
    wait_for(lambda: on_the_wire()[-1] == (0, 0, 0, 0, 0), "a hover PCMD at the fake")


def test_frames_are_decoded_stamped_at_capture_and_numbered(backend: BebopBackend) -> None:
    t0 = backend.clock_ns()
    frames: list = []

    def thirty_frames() -> bool:
        frames.extend(backend.poll().frames)
        return len(frames) >= 30

    wait_for(thirty_frames, "30 decoded frames")
    assert all(f.image.shape == (480, 856) and f.image.dtype == np.uint8 for f in frames)
    assert [f.seq for f in frames] == list(range(frames[0].seq, frames[0].seq + len(frames)))
    stamps = [f.stamp_ns for f in frames]
    # On the backend's clock, the capture (the fake's RTCP synced it at start): in order,
    # before now, none older than the second the start waits for the sync at most.
    assert stamps == sorted(stamps) and stamps[-1] <= backend.clock_ns()
    assert t0 - 1_500_000_000 < stamps[0]
    assert frames[-1].stamp_kind == "capture"


def test_the_clock_is_the_epoch_at_construction_advanced_by_the_monotonic_clock() -> None:
    mono_ns = [5_000_000_000]
    epoch_ns = 1_700_000_000_000_000_000
    b = BebopBackend(
        BebopOptions(ip="127.0.0.1"), monotonic_ns=lambda: mono_ns[0], epoch_ns=lambda: epoch_ns
    )
    assert b.clock_ns() == epoch_ns
    mono_ns[0] += 1_234_567
    assert b.clock_ns() == epoch_ns + 1_234_567


def test_take_off_land_and_emergency_reach_the_drone(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    states: set[str] = set()

    def hovering(tel: Telemetry) -> bool:
        states.add(tel.flying_state)
        return tel.flying_state == "hovering"

    poll_until(backend, hovering, "hovering after take-off")
    assert "takingoff" in states
    backend.land()
    poll_until(backend, lambda t: t.flying_state == "landing", "landing")
    backend.emergency()
    tel = poll_until(backend, lambda t: t.flying_state == "emergency", "the emergency state")
    assert tel.battery_pct <= 100.0
    assert cmds.EMERGENCY.name in fake.commands


def test_every_arsdk_flying_state_maps_to_a_schema_state() -> None:
    assert set(BEBOP_STATES) == set(cmds.FlyingState)
    assert set(BEBOP_STATES.values()) <= set(FLYING_STATES)
    assert BEBOP_STATES[cmds.FlyingState.EMERGENCY] == "emergency"


def test_no_drone_fails_clearly_and_leaves_nothing_running() -> None:
    before = {t.name for t in threading.enumerate()}
    port = free_tcp_port()
    b = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=port, handshake_timeout_s=0.5))
    with pytest.raises(ConnectionError, match=f"127.0.0.1:{port}"):
        b.start()
    assert b.client is None
    # start() joined what it had started before raising: nothing is left to wait for.
    extra = {t.name for t in threading.enumerate() if t.is_alive()} - before
    assert not extra & {"arsdk-rx", "arsdk-link", "video-rx"}
    b.stop()  # idempotent


def test_calls_before_start_raise_a_clear_error() -> None:
    b = BebopBackend(BebopOptions(ip="127.0.0.1"))
    with pytest.raises(RuntimeError, match="not started"):
        b.poll()
    with pytest.raises(RuntimeError, match="not started"):
        b.send_pcmd(HOVER)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"ip": ""}, "ip"),
        ({"discovery_port": 0}, "discovery_port"),
        ({"discovery_port": 70000}, "discovery_port"),
        ({"camera_height_landed_m": -0.1}, "camera_height_landed_m"),
        ({"loss_timeout_s": 0.0}, "loss_timeout_s"),
        ({"setup_timeout_s": float("nan")}, "setup_timeout_s"),
    ],
)
def test_bad_options_are_rejected_naming_the_field(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BebopOptions(**kw)


def test_options_come_from_the_bridge_settings() -> None:
    settings = BridgeSettings(backend="bebop", color=True, ip="127.0.0.2", discovery_port=45555)
    opts = options_from_settings(settings)
    assert (opts.ip, opts.discovery_port, opts.color) == ("127.0.0.2", 45555, True)


def test_every_unit_decoded_is_handed_over_and_decodes_again_to_the_same_frames(
    backend: BebopBackend,
) -> None:
    from helipad.h264 import H264Decoder

    frames: list = []
    units: list = []

    def thirty_frames() -> bool:
        tel = backend.poll()
        frames.extend(tel.frames)
        units.extend(tel.video)
        return len(frames) >= 30

    wait_for(thirty_frames, "30 decoded frames")
    # Numbered in decoding order, from the first unit on; a frame takes its unit's seq.
    assert [u.seq for u in units] == list(range(len(units)))
    assert units[0].keyframe and all(u.encoding == "mono8" for u in units)
    by_seq = {u.seq: u for u in units}
    assert all(by_seq[f.seq].stamp_ns == f.stamp_ns for f in frames)
    # What replay does: a fresh decoder fed the same units gives the same pixels.
    decoder = H264Decoder()
    again = {u.seq: decoder.decode(u.data)[-1] for u in units}
    assert all(np.array_equal(again[f.seq], f.image) for f in frames)
