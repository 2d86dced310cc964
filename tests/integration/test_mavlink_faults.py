"""MAVLink link faults, the ``mavlink`` backend against the fake PX4 autopilot over real UDP.

Each fault must end in a hold or a landing, never in a stale setpoint flown: the stream
stopping (the companion dies), the gate saying hover, the autopilot rebooting, another
system on the link (wrong system id), garbage bytes. A small driver stands in for the
bridge's loop (poll, and the gate's output at 20 Hz) so each fault is placed exactly.
The time to hold is measured on the fake's clock and printed.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pytest

from services.bebop_bridge import mavproto as mp
from services.bebop_bridge.mavlink import MavlinkBackend, MavlinkOptions
from services.bebop_bridge.mavproto import mav
from services.common.procs import free_udp_port
from services.fake_autopilot import AutopilotParams, FakeAutopilot, FakeAutopilotConfig

pytestmark = pytest.mark.integration


@dataclass
class Driver:
    """The bridge's part: poll the backend, hand it ``command`` (None = hover) at 20 Hz."""

    backend: MavlinkBackend
    command: np.ndarray | None = None
    flying_state: str = "unknown"
    altitudes: list[float] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        while not self.stop.is_set():
            tel = self.backend.poll()
            self.flying_state = tel.flying_state
            self.altitudes += [a.z_m for a in tel.altitudes]
            if tel.flying_state in ("hovering", "flying"):
                self.backend.send_velocity(self.command)
            self.stop.wait(0.05)


def _wait(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@contextmanager
def flight(system_id: int = 0, fake_sysid: int = 1) -> Iterator[tuple[FakeAutopilot, Driver]]:
    mport, vport = free_udp_port(), free_udp_port()
    backend = MavlinkBackend(
        MavlinkOptions(
            connect=f"udp:127.0.0.1:{mport}", camera=f"rtp://127.0.0.1:{vport}", system_id=system_id
        )
    )
    backend.start()
    fake = FakeAutopilot(
        FakeAutopilotConfig(
            connect=f"udpout:127.0.0.1:{mport}",
            video_to=f"127.0.0.1:{vport}",
            render=False,
            params=AutopilotParams(system_id=fake_sysid, takeoff_alt_m=1.0),
        )
    )
    driver = Driver(backend)
    thread = threading.Thread(target=driver.run, daemon=True)
    thread.start()
    try:
        yield fake, driver
    finally:
        driver.stop.set()
        thread.join(2.0)
        backend.stop()
        fake.close()


def _offboard(fake: FakeAutopilot, driver: Driver, v: tuple[float, ...] = (0.3, 0, 0, 0)) -> None:
    _wait(lambda: driver.backend.connected, 5.0, "the vehicle's heartbeat")
    driver.backend.takeoff()
    _wait(lambda: fake.vehicle.flying_state == "hovering", 15.0, "the take-off")
    driver.command = np.array(v, dtype=np.float64)
    _wait(lambda: fake.vehicle.mode == mp.PX4_OFFBOARD, 5.0, "OFFBOARD")


def _mode_time(fake: FakeAutopilot, name: str, after: float) -> float:
    return next(t for t, m in fake.vehicle.events.modes if m == name and t >= after)


def _report(fault: str, outcome: str, time_to_hold_s: float | None) -> None:
    print(
        json.dumps(
            {
                "fault": fault,
                "outcome": outcome,
                "time_to_hold_s": None if time_to_hold_s is None else round(time_to_hold_s, 3),
            }
        )
    )


@pytest.mark.timeout(60)
def test_the_stream_stopping_leaves_the_vehicle_holding_after_half_a_second() -> None:
    with flight() as (fake, driver):
        _offboard(fake, driver)
        fake.deafen(True)  # the companion dies / the link is cut: nothing more arrives
        _wait(lambda: fake.vehicle.mode == mp.PX4_HOLD, 3.0, "the failsafe")
        last_setpoint = fake.setpoint_times[-1]
        held = _mode_time(fake, "AUTO.LOITER", last_setpoint) - last_setpoint
        _report("stream stopped", "hold (PX4 failsafe)", held)
        assert 0.45 <= held <= 0.8
        assert driver.backend.counters["holds"] == 0  # the vehicle's own failsafe, not ours
        assert "offboard setpoints lost -> hold" in fake.vehicle.events.failsafes[-1][1]
        fake.deafen(False)  # the link is back: the vehicle stays in its hold
        _wait(lambda: driver.backend.overridden, 3.0, "the failsafe seen as an override")
        time.sleep(1.5)
        assert fake.vehicle.mode == mp.PX4_HOLD


@pytest.mark.timeout(60)
def test_the_gate_saying_hover_puts_the_vehicle_in_its_hold_with_zero_setpoints() -> None:
    with flight() as (fake, driver):
        _offboard(fake, driver)
        t0 = time.monotonic()
        driver.command = None
        _wait(lambda: fake.vehicle.mode == mp.PX4_HOLD, 2.0, "the hold")
        _report("gate hover", "hold (asked)", _mode_time(fake, "AUTO.LOITER", t0) - t0)
        time.sleep(0.3)
        assert fake.vehicle.setpoint is not None
        assert np.all(fake.vehicle.setpoint.v_flu == 0.0)  # the stream carries zeros
        assert fake.vehicle.mode == mp.PX4_HOLD


@pytest.mark.timeout(60)
def test_an_autopilot_reboot_ends_in_a_hold_and_the_old_setpoint_is_never_flown() -> None:
    with flight() as (fake, driver):
        _offboard(fake, driver)
        t0 = time.monotonic()
        fake.reboot(silent_s=1.0)
        assert fake.vehicle.mode == mp.PX4_HOLD and fake.vehicle.setpoint is None
        # Silent: nothing reaches the vehicle, it holds on its own.
        time.sleep(0.8)
        assert fake.vehicle.mode == mp.PX4_HOLD and fake.vehicle.setpoint is None
        _wait(lambda: driver.backend.counters["reboots"] >= 1, 3.0, "the reboot detected")
        _report(
            "autopilot rebooted",
            "hold (comes back in AUTO.LOITER; no OFFBOARD until cmd/resume)",
            _mode_time(fake, "AUTO.LOITER", t0) - t0,
        )
        time.sleep(2.0)  # commands keep coming; the backend does not take the vehicle back
        assert driver.backend.overridden and fake.vehicle.mode == mp.PX4_HOLD
        driver.backend.resume()  # the operator's cmd/resume
        _wait(lambda: fake.vehicle.mode == mp.PX4_OFFBOARD, 5.0, "OFFBOARD again")


@pytest.mark.timeout(60)
def test_a_pilot_switching_out_of_offboard_keeps_the_vehicle() -> None:
    with flight() as (fake, driver):
        _offboard(fake, driver)
        with fake._lock:  # the RC mode switch to Hold, inside the autopilot
            fake.vehicle._enter(mp.PX4_HOLD, time.monotonic())
        _wait(lambda: driver.backend.overridden, 3.0, "the override seen")
        time.sleep(2.0)
        assert fake.vehicle.mode == mp.PX4_HOLD
        assert "OFFBOARD" not in [m for _, m in fake.vehicle.events.modes[-1:]]
    _report("pilot switches to Hold", "hold kept (no mode request of ours)", None)


@pytest.mark.timeout(60)
def test_another_system_on_the_link_is_ignored() -> None:
    with flight() as (fake, driver):
        _offboard(fake, driver, (0.0, 0.0, 0.0, 0.0))
        intruder = mp.mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{driver.backend.options.connect.rsplit(':', 1)[1]}",
            source_system=7,
            source_component=1,
            dialect=mp.DIALECT,
        )
        try:
            for _ in range(30):
                intruder.mav.heartbeat_send(
                    mav.MAV_TYPE_QUADROTOR,
                    mav.MAV_AUTOPILOT_PX4,
                    0,
                    mp.PX4_OFFBOARD.custom_mode,
                    mav.MAV_STATE_ACTIVE,
                )
                intruder.mav.local_position_ned_send(10, 0, 0, -50.0, 0, 0, 0)
                intruder.mav.extended_sys_state_send(0, mav.MAV_LANDED_STATE_ON_GROUND)
                time.sleep(0.03)
        finally:
            intruder.close()
        time.sleep(0.3)
        assert driver.backend.counters["other_system"] >= 30
        assert max(driver.altitudes[-5:]) < 2.0  # the intruder's 50 m was never believed
        assert driver.flying_state in ("hovering", "flying")
        assert fake.vehicle.mode == mp.PX4_OFFBOARD
    _report("another system id on the link", "ignored (flight continues)", None)


@pytest.mark.timeout(30)
def test_a_vehicle_with_the_wrong_system_id_is_never_flown() -> None:
    with flight(system_id=5, fake_sysid=1) as (fake, driver):
        time.sleep(1.5)
        assert not driver.backend.connected
        driver.backend.takeoff()
        time.sleep(0.5)
        assert driver.backend.counters["other_system"] > 0
        assert not fake.vehicle.armed and fake.vehicle.flying_state == "landed"
        assert fake.counters["commands"] == 0 and fake.counters["setpoints"] == 0
    _report("wrong system id (only vehicle)", "never connected, nothing sent", None)


@pytest.mark.timeout(60)
def test_garbage_bytes_both_ways_are_skipped_and_the_flight_ends_in_a_landing() -> None:
    rng = np.random.default_rng(7)
    with flight() as (fake, driver):
        _offboard(fake, driver)
        port = int(driver.backend.options.connect.rsplit(":", 1)[1])
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for i in range(100):
                junk = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
                if i % 10 == 0:
                    junk = b"\xfd" + junk  # a MAVLink 2 start byte then nonsense
                fake.inject(junk)
                sock.sendto(os.urandom(64), ("127.0.0.1", port))
                time.sleep(0.01)
        time.sleep(0.3)
        assert fake.vehicle.mode == mp.PX4_OFFBOARD  # still flying fresh setpoints
        assert driver.backend.counters["bad_data"] > 0
        assert fake.vehicle.setpoint is not None
        assert time.monotonic() - fake.setpoint_times[-1] < 0.2
        driver.command = None
        driver.backend.land()
        _wait(lambda: fake.vehicle.flying_state == "landed", 15.0, "the landing")
    _report("garbage bytes", "ignored, then landed", None)
