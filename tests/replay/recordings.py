"""Short run files made in one process, recorded as a live run would record them.

:func:`live_run` renders the bridge's part of a short descent over the paper pad
(frames with the simulator's renderer, camera info, altitude at 5 Hz) and a scripted
flight state, and feeds them to the real tracker, detector and ibvs
(:class:`services.replay.inprocess.Harness`) chained as on the bus: a message is
handed to every service whose table row subscribes to it, and what a service
publishes is written to the file and delivered a fixed latency later. What timing
decided live is scripted instead: frames the tracker never saw (replaced unread on
its latest-value input) and how long the detector takes to answer.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import schemas
from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose
from helipad.pad import PAPER
from helipad.render import render_view
from schemas import keys
from schemas.io import consumers_of
from services.mcaptools.writer import RunWriter
from services.replay.inprocess import Harness
from services.replay.recording import REPLAYED, Recorded

FRAME_NS = 33_333_333
T0_NS = 1_700_000_000_000_000_000
#: Half the Bebop's stream size: small files, the same optics.
CAMERA = BEBOP2.scaled(BEBOP2.width_px // 2, BEBOP2.height_px // 2)


@dataclass(frozen=True)
class LiveRun:
    """One scripted run.

    Attributes
    ----------
    frames : int
        Frames at 30 per second.
    start : tuple of float
        ``(x_m, y_m, z_m, yaw_rad)`` of the camera over the pad at the start; it
        closes in and descends exponentially (time constant ``tau_s``).
    color : bool
        BGR frames instead of grey.
    seed : int
        Seed of the image noise.
    states : tuple of (int, str)
        ``(frame index, flying state)``: a ``state`` published with that frame.
    missed_frames : tuple of int
        Frames the tracker never processes.
    tracker_ms, detector_ms, ibvs_ms : float
        From a service consuming a message to its outputs being heard.
    """

    frames: int
    start: tuple[float, float, float, float] = (0.3, -0.2, 2.0, 0.4)
    tau_s: float = 2.0
    color: bool = False
    seed: int = 0
    states: tuple[tuple[int, str], ...] = ((0, "hovering"),)
    missed_frames: tuple[int, ...] = ()
    tracker_ms: float = 4.0
    detector_ms: float = 95.0
    ibvs_ms: float = 1.0


def live_run(path: Path, spec: LiveRun, vehicle: str = keys.DEFAULT_VEHICLE) -> Path:
    """Write the run file of ``spec`` to ``path`` (see the module docstring)."""
    harness = {name: Harness(name, vehicle, env={}) for name in REPLAYED}
    latency_ns = {"tracker": spec.tracker_ms, "detector": spec.detector_ms, "ibvs": spec.ibvs_ms}
    events: list[tuple[int, int, str, bytes]] = []  # (log time, order, key name, payload)
    order = 0

    def publish(t_ns: int, name: str, payload: bytes) -> None:
        nonlocal order
        heapq.heappush(events, (t_ns, order, name, payload))
        order += 1

    for t_ns, name, msg in _bridge(spec):
        publish(t_ns, name, schemas.encode(msg))
    missed = set(spec.missed_frames)
    with RunWriter(path) as writer:
        while events:
            t_ns, _, name, payload = heapq.heappop(events)
            writer.write(keys.key_expr(name, vehicle), payload, t_ns)
            for service in consumers_of(name):
                if service not in harness or name not in harness[service].wanted:
                    continue
                if service == "tracker" and name == "camera/image" and _seq(payload) in missed:
                    continue
                h = harness[service]
                h.handle(Recorded(keys.key_expr(name, vehicle), name, vehicle, payload, t_ns,
                                  t_ns, 0))  # fmt: skip
                for i, (out, out_payload) in enumerate(h.take()):
                    publish(t_ns + int(latency_ns[service] * 1e6) + i * 1000, out, out_payload)
    return path


def _bridge(spec: LiveRun) -> Iterator[tuple[int, str, schemas.Message]]:
    """What the bridge publishes, with the log times the recorder hears it at."""
    states = dict(spec.states)
    x0, y0, z0, yaw0 = spec.start
    for i in range(spec.frames):
        stamp = T0_NS + i * FRAME_NS
        decay = float(np.exp(-i * FRAME_NS / 1e9 / spec.tau_s))
        z_m = max(0.4, z0 * decay)
        pose = CameraPose(x0 * decay, y0 * decay, z_m, yaw0 * decay)
        view = render_view(PAPER, CAMERA, pose, PadPose(), np.random.default_rng(spec.seed + i),
                           color=spec.color)  # fmt: skip
        yield stamp + 2_000_000, "camera/image", schemas.CameraImage.from_array(view.image,
                                                                                 stamp, i)
        if i % 30 == 0:
            yield stamp + 1_000_000, "camera/info", schemas.CameraInfo.from_intrinsics(
                CAMERA, stamp, "sim")
        if i in states:
            yield stamp + 500_000, "state", schemas.VehicleState(stamp, states[i], 80.0, "sim",
                                                                 True)
        if i % 6 == 3:
            yield stamp + 1_500_000, "altitude", schemas.Altitude(stamp, i // 6, z_m, "sim")


def _seq(payload: bytes) -> int:
    return int(schemas.decode(payload, schemas.CameraImage).seq)


#: The runs whose outputs are kept as references (``tests/data/replay``).
REFERENCE_RUNS: dict[str, LiveRun] = {
    # Search, a detection answered three frames late (applied after a later frame),
    # tracking and servoing once hovering.
    "descent": LiveRun(45, seed=3, states=((0, "landed"), (4, "takingoff"), (8, "hovering"))),
    # Colour frames from another start, frames the tracker missed, and the vehicle
    # leaving the air before the end (the ibvs stops stepping).
    "missed_frames": LiveRun(36, (-0.4, 0.3, 1.6, -0.5), color=True, seed=11,
                             states=((0, "hovering"), (30, "landing")),
                             missed_frames=(2, 3, 9, 20, 21, 22), detector_ms=60.0),
}  # fmt: skip
