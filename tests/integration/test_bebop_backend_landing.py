"""End to end with the bebop backend: the fake Bebop 2 is landed on its pad by the system.

The bridge with a real ``BebopBackend`` in a thread of the test, the router, tracker,
detector and ibvs as processes (``services.launch``), the fake in-process so its
simulator's ground truth gives the touchdown error. Its video is 200 ms late and its
clock 5 s off ours: the frames are stamped at their capture all the same (RTCP), which
the fake's own capture times check, frame by frame, during the whole landing. The
other way in, ``helipad up
--backend bebop`` against ``python -m services.fake_bebop`` (every part a process, as a
user runs it), lands in ``test_bebop_video_replay.py``, which records that landing too.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from helipad.sim.video import VideoLinkParams
from services.bebop_bridge.bebop import BebopBackend, BebopOptions
from services.bebop_bridge.service import BridgeSettings
from services.fake_bebop import FakeBebop, FakeConfig
from services.launch import (
    Observer,
    RunOptions,
    Stack,
    bridge_in_thread,
    service_specs,
    wait_alive,
)

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]
VEHICLE = "bebopland"


@pytest.mark.timeout(150)
def test_the_bebop_backend_lands_the_fake_on_its_pad_like_the_sim_backend(tmp_path: Path) -> None:
    opts = RunOptions(vehicle=VEHICLE, backend="bebop")
    specs = [s for s in service_specs(opts) if s.name != "bebop_bridge"]
    config = FakeConfig(video_link=VideoLinkParams(latency_s=0.2), clock_offset_s=5.0)
    with Stack(tmp_path / "logs") as stack, FakeBebop(config) as fake:
        endpoint = stack.start_router("router")
        for spec in specs:
            stack.start_service(spec, endpoint)
        backend = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port))
        settings = BridgeSettings(vehicle=VEHICLE, backend="bebop")
        with bridge_in_thread(endpoint, VEHICLE, backend, settings, "up") as (node, bridge, stop):
            try:
                observer = Observer(node)
                wait_alive(node, ["bebop_bridge", *(s.name for s in specs)], stack)
                observer.take_off(stack)
                landed = observer.until_landed(stack, 70.0)
            finally:
                stopped = stop()
        assert stopped, "the bridge thread did not end"
        # Each frame's stamp against its capture (the fake's clock is the monotonic one
        # the backend's clock advances with).
        offset_ns = backend.clock_ns() - time.monotonic_ns()
        truth = {c.rtp_timestamp: c.t_s for c in fake.captures}
        stamp_err_ms = [
            abs(stamp_ns - round(truth[rtp] * 1e9) - offset_ns) * 1e-6
            for rtp, stamp_ns, kind in backend.stamp_log
            if kind == "capture" and rtp in truth
        ]
        world = fake.vehicle.world
        drone, pad = world.drone.state, world.pad_pose()
        pos_err_m = math.hypot(drone.position_m[0] - pad.x_m, drone.position_m[1] - pad.y_m)
        yaw_err = (drone.yaw_rad - pad.yaw_rad + math.pi / 2) % math.pi - math.pi / 2
        stats = bridge.stats()
        gaps_ms = np.diff([p.t_s for p in fake.pcmds]) * 1e3
        pcmd_intervals_ms = {
            "median": round(float(np.median(gaps_ms)), 2),
            "p95": round(float(np.percentile(gaps_ms, 95)), 2),
        }
        print(
            json.dumps(
                {
                    "landed": landed,
                    "pos_err_m": round(pos_err_m, 4),
                    "yaw_err_deg": round(abs(math.degrees(yaw_err)), 2),
                    "latency_ms": stats["latency_ms"],
                    "frames": stats["frames_published"],
                    "dropped": observer.obs.dropped(),
                    "pcmd_interval_ms": pcmd_intervals_ms,
                    "latency_from": stats["latency_from"],
                    "frame_stamps": stats["frame_stamps"],
                    "stamp_abs_err_ms": {
                        "n": len(stamp_err_ms),
                        "median": round(float(np.median(stamp_err_ms)), 3),
                        "p95": round(float(np.percentile(stamp_err_ms, 95)), 3),
                    },
                }
            )
        )
    assert landed, f"no landing; logs in {tmp_path / 'logs'}"
    assert drone.flying_state == "landed"
    assert pos_err_m < 0.10
    assert abs(math.degrees(yaw_err)) < 5.0
    assert stats["frames_published"] > 100 and stats["commands_accepted"] > 30
    assert stats["latency_from"] == "capture" and stats["frame_stamps"]["arrival"] == 0
    assert stats["latency_ms"]["p50"] is not None and stats["latency_ms"]["p50"] > 200
    assert len(stamp_err_ms) > 100
    assert np.median(stamp_err_ms) < 2.0 and np.percentile(stamp_err_ms, 95) < 5.0
    assert 45.0 <= pcmd_intervals_ms["median"] <= 55.0  # one 20 Hz pacer on the wire
