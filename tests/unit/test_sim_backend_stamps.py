"""Sim backend stamps: every altitude stamped at or before a frame is published before it.

That ordering is what makes the ibvs's "latest altitude at or before the frame's stamp"
independent of message races, so a replay reproduces the live run exactly.
"""

from __future__ import annotations

import numpy as np

from helipad.pad import get_profile
from helipad.pcmd import Pcmd
from services.bebop_bridge.sim import SimBackend
from tests.timing import SteppedClock


def test_no_altitude_published_after_a_frame_predates_it_even_when_the_bridge_runs_late():
    clock = SteppedClock(per_read_s=0.009)  # a render takes time
    backend = SimBackend(
        get_profile("paper"), "static", 3, monotonic_ns=clock.ns, epoch_ns=lambda: 1_000_000_000_000
    )
    backend.start()
    try:
        published: list[tuple[str, int]] = []  # (kind, stamp) in publication order
        rng = np.random.default_rng(0)
        for _ in range(120):
            clock.advance(float(rng.choice([0.020, 0.033, 0.070, 0.140])))  # on time .. very late
            tel = backend.poll()
            published += [("altitude", a.stamp_ns) for a in tel.altitudes]
            published += [("frame", f.stamp_ns) for f in tel.frames]
        frames = [s for kind, s in published if kind == "frame"]
        altitudes = [s for kind, s in published if kind == "altitude"]
        assert len(frames) > 50 and len(altitudes) > 10
        newest_frame = -1
        for kind, stamp in published:
            if kind == "frame":
                newest_frame = max(newest_frame, stamp)
            else:
                assert stamp > newest_frame, "an altitude older than a published frame came late"
        assert altitudes == sorted(altitudes)
    finally:
        backend.stop()


def _flying_backend(clock: SteppedClock) -> SimBackend:
    backend = SimBackend(
        get_profile("paper"), "static", 5, monotonic_ns=clock.ns, epoch_ns=lambda: 1_000_000_000_000
    )
    backend.start()
    backend.takeoff()
    for _ in range(400):
        clock.advance(0.033)
        if backend.poll().flying_state == "hovering":
            return backend
    raise AssertionError("the simulated drone never finished its take-off")


def test_a_stalled_bridge_does_not_fly_its_last_command_into_the_ground():
    clock = SteppedClock()
    backend = _flying_backend(clock)
    try:
        world = backend._require_world()
        z0 = float(world.drone.state.position_m[2])
        backend.send_pcmd(Pcmd(1, 0, 0, 0, -100))  # full descent, then the bridge stalls
        clock.advance(2.0)
        backend.poll()
        dropped_m = z0 - float(world.drone.state.position_m[2])
        # at most ~0.5 s of a 1 m/s descent (plus the lag to stop), not 2 s of it
        assert 0.1 < dropped_m < 0.75, dropped_m
        assert backend.stale_pcmd_hovers == 1
        assert world.drone.state.flying_state == "hovering"
    finally:
        backend.stop()


def test_commands_sent_at_the_pcmd_rate_are_never_taken_for_stale():
    clock = SteppedClock()
    backend = _flying_backend(clock)
    try:
        for _ in range(60):  # 3 s of 20 Hz forward commands
            backend.send_pcmd(Pcmd(1, 0, 20, 0, 0))
            clock.advance(0.050)
            backend.poll()
        assert backend.stale_pcmd_hovers == 0
        assert backend._require_world().drone.state.flying_state == "flying"
    finally:
        backend.stop()
