"""Short run files made in one process, recorded as a live run would record them.

:func:`live_run` renders the bridge's part of a short descent over the paper pad
(frames with the simulator's renderer, camera info, altitude at 5 Hz) and a scripted
flight state, and feeds them to the real tracker, detector and ibvs
(:class:`services.replay.inprocess.Harness`) chained as on the bus: a message is
handed to every service whose table row subscribes to it, and what a service
publishes is written to the file and delivered when its handling ends. How long a
service stays busy is scripted (``LiveRun.busy_ms``): what arrives meanwhile waits in its
real subscriptions, so a slow tracker drops frames and takes detections in late, as live.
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
    busy_ms : tuple of (str, float)
        Service -> how long handling one message keeps it busy: what arrives meanwhile
        waits in its subscriptions (a latest-value one keeps the newest only), and its
        outputs are heard when the handling ends.
    video_latency_ms : float
        Capture to publication of each frame (its stamp stays the capture time); the
        altitude and ``state`` are stamped when published, as the bridges do, so they
        are newer than the frames in flight and the ibvs steps late features.
    state_every : int
        Also publish the current flying state every this many frames (0: never), as the
        bridge does at 2 Hz; its order against a late track is not recorded.
    """

    frames: int
    start: tuple[float, float, float, float] = (0.3, -0.2, 2.0, 0.4)
    tau_s: float = 2.0
    color: bool = False
    seed: int = 0
    states: tuple[tuple[int, str], ...] = ((0, "hovering"),)
    busy_ms: tuple[tuple[str, float], ...] = (("tracker", 8.0), ("detector", 95.0), ("ibvs", 1.0))
    video_latency_ms: float = 0.0
    state_every: int = 0


class _Live:
    """The services of one run, each busy for a while after handling, as on the bus."""

    def __init__(self, spec: LiveRun, vehicle: str, writer: RunWriter) -> None:
        self.vehicle, self.writer = vehicle, writer
        self.harness = {name: Harness(name, vehicle, env={}) for name in REPLAYED}
        self.busy_ns = {name: int(ms * 1e6) for name, ms in spec.busy_ms}
        self.free_at = dict.fromkeys(self.harness, 0)
        self.events: list[tuple[int, int, str, bytes]] = []  # (time, order, key or wake, ...)
        self._order = 0

    def push(self, t_ns: int, what: str, payload: bytes = b"") -> None:
        heapq.heappush(self.events, (t_ns, self._order, what, payload))
        self._order += 1

    def run(self) -> None:
        while self.events:
            t_ns, _, what, payload = heapq.heappop(self.events)
            if what.startswith("wake:"):
                self._round(what[5:], t_ns)
                continue
            key = keys.key_expr(what, self.vehicle)
            self.writer.write(key, payload, t_ns)
            for service in consumers_of(what):
                h = self.harness.get(service)
                if h is None or what not in h.wanted:
                    continue
                h.node.deliver(Recorded(key, what, self.vehicle, payload, t_ns, t_ns, 0))
                if self.free_at[service] <= t_ns:
                    self._round(service, t_ns)

    def _round(self, service: str, t_ns: int) -> None:
        """The runner's round: hand over everything pending, in table order."""
        h = self.harness[service]
        handled = h.inputs.handle_pending()
        if not handled:
            return
        end = t_ns + handled * self.busy_ns[service]
        for i, (key, payload) in enumerate(h.take()):
            self.push(end + i * 1000, key, payload)
        self.free_at[service] = end
        self.push(end, f"wake:{service}")


def live_run(path: Path, spec: LiveRun, vehicle: str = keys.DEFAULT_VEHICLE) -> Path:
    """Write the run file of ``spec`` to ``path`` (see the module docstring)."""
    return live_run_dropped(path, spec, vehicle)[0]


def live_run_dropped(
    path: Path, spec: LiveRun, vehicle: str = keys.DEFAULT_VEHICLE
) -> tuple[Path, dict[str, int]]:
    """:func:`live_run`, and what each service's subscriptions dropped (``"tracker
    camera/image"`` -> frames replaced unread)."""
    with RunWriter(path) as writer:
        live = _Live(spec, vehicle, writer)
        for t_ns, name, msg in _bridge(spec):
            live.push(t_ns, name, schemas.encode(msg))
        live.run()
    dropped = {
        f"{name} {key}": h.dropped(key) for name, h in live.harness.items() for key in h.wanted
    }
    return path, {k: n for k, n in dropped.items() if n}


def _bridge(spec: LiveRun) -> Iterator[tuple[int, str, schemas.Message]]:
    """What the bridge publishes, with the log times the recorder hears it at."""
    states = dict(spec.states)
    x0, y0, z0, yaw0 = spec.start
    late_ns = int(spec.video_latency_ms * 1e6)
    state = "landed"
    for i in range(spec.frames):
        stamp = T0_NS + i * FRAME_NS
        state = states.get(i, state)
        decay = float(np.exp(-i * FRAME_NS / 1e9 / spec.tau_s))
        z_m = max(0.4, z0 * decay)
        pose = CameraPose(x0 * decay, y0 * decay, z_m, yaw0 * decay)
        view = render_view(
            PAPER, CAMERA, pose, PadPose(), np.random.default_rng(spec.seed + i), color=spec.color
        )
        yield (
            stamp + late_ns + 2_000_000,
            "camera/image",
            schemas.CameraImage.from_array(view.image, stamp, i),
        )
        if i % 30 == 0:
            yield (
                stamp + 1_000_000,
                "camera/info",
                schemas.CameraInfo.from_intrinsics(CAMERA, stamp, "sim"),
            )
        published = late_ns > 0  # late video: altitude and state stamped when published
        if i in states:
            at = stamp + 500_000 if published else stamp
            yield stamp + 500_000, "state", schemas.VehicleState(at, state, 80.0, "sim", True)
        elif spec.state_every and i % spec.state_every == 0:  # the bridge's own 2 Hz tick
            at = stamp + 20_000_000
            yield at, "state", schemas.VehicleState(at, state, 80.0, "sim", True)
        if i % 6 == 3:
            at = stamp + 1_500_000 if published else stamp
            yield stamp + 1_500_000, "altitude", schemas.Altitude(at, i // 6, z_m, "sim")


#: The runs whose outputs are kept as references (``tests/data/replay``).
REFERENCE_RUNS: dict[str, LiveRun] = {
    # Search, a detection answered three frames late (applied after a later frame),
    # tracking and servoing once hovering.
    "descent": LiveRun(45, seed=3, states=((0, "landed"), (4, "takingoff"), (8, "hovering"))),
    # Colour frames from another start, a tracker slower than the frames (it drops some,
    # and takes detections in after the frame it was busy with), and the vehicle
    # leaving the air before the end (the ibvs stops stepping).
    "slow_tracker": LiveRun(
        36,
        (-0.4, 0.3, 1.6, -0.5),
        color=True,
        seed=11,
        states=((0, "hovering"), (30, "landing")),
        busy_ms=(("tracker", 45.0), ("detector", 60.0), ("ibvs", 1.0)),
    ),
    # Frames 150 ms late (features stepped ~0.15 s old, brought forward by the delay
    # compensation), states at 2 Hz newer than every frame in flight, and an ibvs busy
    # long enough that a state and a track wait together (handed over in table order).
    "late_video": LiveRun(
        60,
        (0.35, 0.25, 1.8, 0.3),
        seed=5,
        states=((0, "hovering"),),
        busy_ms=(("tracker", 8.0), ("detector", 95.0), ("ibvs", 20.0)),
        video_latency_ms=140.0,
        state_every=15,
    ),
}
