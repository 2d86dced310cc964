"""The bebop backend against a real BebopClient talking to an in-process fake Bebop 2.

Everything on loopback with free ports; the fake flies the simulator and streams a
cheap test pattern (no scene rendering), so each test takes a second or two.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from helipad.pcmd import HOVER, Pcmd, PcmdLimits
from schemas.messages import ALTITUDE_SOURCES, FLYING_STATES
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.backend import Telemetry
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


def collect(backend: BebopBackend, seconds: float,
            each: Callable[[Telemetry], None] | None = None) -> list[Telemetry]:  # fmt: skip
    """Poll like the bridge does (every 10 ms) for ``seconds``."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        tel = backend.poll()
        out.append(tel)
        if each is not None:
            each(tel)
        time.sleep(0.01)
    return out


def poll_until(backend: BebopBackend, predicate: Callable[[Telemetry], bool],
               timeout_s: float = 5.0) -> Telemetry | None:  # fmt: skip
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        tel = backend.poll()
        if predicate(tel):
            return tel
        time.sleep(0.01)
    return None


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
    tel = poll_until(backend, lambda t: t.flying_state != "unknown"
                     and reported <= backend.drone_settings.keys())  # fmt: skip
    assert tel is not None and tel.connected and tel.flying_state == "landed"
    assert backend.camera_tilt_deg == pytest.approx(-90.0)  # reported back by the drone
    # The drone's own reports of its settings came back and were recorded.
    assert backend.drone_settings["max_tilt_deg"] == pytest.approx(15.0)
    assert backend.drone_settings["max_rotation_speed_dps"] == pytest.approx(100.0)


def test_custom_limits_reach_the_drone() -> None:
    limits = PcmdLimits(math.radians(20.0), 1.5, math.radians(60.0))
    with FakeBebop(FakeConfig(render=False, video=False)) as fake:
        b = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port,
                                      limits=limits))  # fmt: skip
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
    on_ground = poll_until(backend, lambda t: bool(t.altitudes))
    assert on_ground is not None
    # Standing: AltitudeChanged says 0; the backend says the camera height, as sim does.
    assert on_ground.altitudes[-1].z_m == pytest.approx(gear_m)
    backend.takeoff()
    readings = []
    for tel in collect(backend, 3.5):
        for alt in tel.altitudes:
            readings.append((alt, float(fake.vehicle.world.drone.state.position_m[2])))
    assert len(readings) >= 15  # ~5 Hz
    for alt, true_z in readings[-3:]:
        # Hovering by now: the simulator's camera height, read a few ms after the report.
        assert alt.z_m == pytest.approx(true_z, abs=0.02)
        assert alt.source == "fused" and alt.source in ALTITUDE_SOURCES
    assert readings[-1][0].z_m > 0.5
    seqs = [a.seq for a, _ in readings]
    stamps = [a.stamp_ns for a, _ in readings]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert stamps == sorted(stamps) and stamps[-1] <= backend.clock_ns()
    gaps_ms = [(b - a) / 1e6 for a, b in itertools.pairwise(stamps)]
    assert 150 < float(np.median(gaps_ms)) < 250


def test_speed_is_reported_in_body_axes_whatever_the_heading(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    assert poll_until(backend, lambda t: t.flying_state == "hovering", 5.0) is not None
    speeds: list[tuple[np.ndarray, np.ndarray]] = []

    def fly_forward(tel: Telemetry) -> None:
        backend.send_pcmd(Pcmd(1, 0, 40, 0, 0))  # nose down: forward
        if tel.speed_body_mps is not None:
            speeds.append((tel.speed_body_mps, fake.vehicle.world.drone.velocity_body_xy()))

    collect(backend, 2.0, fly_forward)
    assert len(speeds) >= 6
    measured, truth = speeds[-1]
    # Heading 1 rad: in the world the drone moves north-west, in the body straight ahead.
    world_v = fake.vehicle.world.drone.state.velocity_mps
    assert abs(world_v[1]) > 0.3 * abs(world_v[0])
    assert measured[0] > 0.3 and abs(measured[1]) < 0.05 * measured[0]
    assert np.allclose(measured, truth, atol=0.1)


def test_pcmd_passes_through_unchanged_and_leaves_at_20_hz(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    assert poll_until(backend, lambda t: t.flying_state == "hovering", 5.0) is not None
    sent = Pcmd(1, -7, 23, 11, -5)
    t0 = time.monotonic()
    next_s = t0
    while time.monotonic() < t0 + 3.0:  # the bridge's 20 Hz loop
        backend.poll()
        backend.send_pcmd(sent)
        next_s += 0.05
        time.sleep(max(0.0, next_s - time.monotonic()))
    received = [p for p in fake.pcmds if p.t_s >= t0 + 0.2]
    assert received
    assert all((p.flag, p.roll, p.pitch, p.yaw, p.gaz) == (1, -7, 23, 11, -5) for p in received)
    span_s = received[-1].t_s - received[0].t_s
    rate_hz = (len(received) - 1) / span_s
    assert 18.0 <= rate_hz <= 22.0
    backend.send_pcmd(HOVER)
    time.sleep(0.15)
    p = fake.pcmds[-1]
    assert (p.flag, p.roll, p.pitch, p.yaw, p.gaz) == (0, 0, 0, 0, 0)


def test_frames_are_decoded_stamped_at_arrival_and_numbered(backend: BebopBackend) -> None:
    t0 = backend.clock_ns()
    frames = [f for tel in collect(backend, 1.5) for f in tel.frames]
    assert len(frames) >= 30  # 30 fps
    assert all(f.image.shape == (480, 856) and f.image.dtype == np.uint8 for f in frames)
    assert [f.seq for f in frames] == list(range(frames[0].seq, frames[0].seq + len(frames)))
    stamps = [f.stamp_ns for f in frames]
    assert stamps == sorted(stamps) and t0 < stamps[0] and stamps[-1] <= backend.clock_ns()
    assert 25 < float(np.median(np.diff(stamps))) / 1e6 < 42
    # On the wall clock (epoch ns), like the sim backend's stamps.
    assert abs(stamps[-1] - time.time_ns()) < 5e9


def test_take_off_land_and_emergency_reach_the_drone(
    fake: FakeBebop, backend: BebopBackend
) -> None:
    backend.takeoff()
    states: set[str] = set()

    def hovering(tel: Telemetry) -> bool:
        states.add(tel.flying_state)
        return tel.flying_state == "hovering"

    assert poll_until(backend, hovering, 6.0) is not None
    assert "takingoff" in states
    backend.land()
    assert poll_until(backend, lambda t: t.flying_state == "landing", 3.0) is not None
    backend.emergency()
    tel = poll_until(backend, lambda t: t.flying_state == "emergency", 3.0)
    assert tel is not None and tel.battery_pct <= 100.0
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
    time.sleep(0.3)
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
    [({"ip": ""}, "ip"), ({"discovery_port": 0}, "discovery_port"),
     ({"discovery_port": 70000}, "discovery_port"),
     ({"camera_height_landed_m": -0.1}, "camera_height_landed_m"),
     ({"loss_timeout_s": 0.0}, "loss_timeout_s"),
     ({"setup_timeout_s": float("nan")}, "setup_timeout_s")],
)  # fmt: skip
def test_bad_options_are_rejected_naming_the_field(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BebopOptions(**kw)


def test_options_come_from_the_bridge_settings() -> None:
    fields = {f.name for f in dataclasses.fields(BridgeSettings)}
    if not {"ip", "discovery_port"} <= fields:
        pytest.skip("BridgeSettings has no ip/discovery_port fields yet (services area)")
    settings = BridgeSettings(backend="bebop", color=True, ip="127.0.0.2",  # type: ignore[call-arg]
                              discovery_port=45555)  # fmt: skip
    opts = options_from_settings(settings)
    assert (opts.ip, opts.discovery_port, opts.color) == ("127.0.0.2", 45555, True)
