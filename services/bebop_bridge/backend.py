"""The interface between the bridge and a vehicle: what every backend provides.

The bridge owns the vehicle through one ``Backend``; the rest of the system cannot tell
backends apart (docs/architecture.md §1.2). A backend is driven from the bridge's single thread:

* ``start()`` connects (or builds the simulated world); ``stop()`` releases everything
  and is idempotent.
* ``clock_ns()`` is the clock every stamp the backend produces is on (frame capture,
  altitude). The bridge reads it when a velocity command arrives, so the latency
  ``clock_ns() - cmd.stamp_ns`` is measured on one clock.
* ``poll()`` returns the telemetry that became available since the last call: camera
  frames (with their capture stamps), altitude readings, measured speed, the flying
  state and, for the simulator, ground truth. It never blocks for long; the sim backend
  advances its world to the current time in it.
* ``send_pcmd(pcmd)`` sends one piloting command (``helipad.pcmd.Pcmd``; flag 0 hovers);
  the bridge calls it at the PCMD rate (20 Hz) with the output of the velocity -> PCMD
  mapping, or ``HOVER`` when the safety gate says so.
* ``takeoff()``, ``land()``, ``emergency()``: the vehicle's own manoeuvres.

``services.bebop_bridge.sim.SimBackend`` is the simulator;
``services.bebop_bridge.bebop.BebopBackend`` (ARSDK3, on ``services.bebop_bridge.arsdk``)
and ``services.bebop_bridge.mavlink.MavlinkBackend`` implement the same interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from helipad.camera import CameraIntrinsics
from helipad.pcmd import Pcmd
from schemas import SimTruth


@dataclass(frozen=True)
class Frame:
    """One camera frame: stamp (backend clock), frame number, pixels.

    ``stamp_kind`` says what the stamp is: ``"capture"``, or ``"arrival"`` (of the first
    packet, when the capture time is not known); None: the backend's one kind
    (``services.bebop_bridge.service.FRAME_STAMPS``).
    """

    seq: int
    stamp_ns: int
    image: NDArray[np.uint8]
    stamp_kind: str | None = None


@dataclass(frozen=True)
class VideoUnit:
    """One H.264 access unit (Annex-B) the backend decoded, in decoding order.

    ``seq`` and ``stamp_ns`` are those of the frame decoded from it; ``encoding``
    (``mono8``/``bgr8``) is what it was decoded to (``schemas.messages.CameraVideo``).
    """

    seq: int
    stamp_ns: int
    data: bytes
    keyframe: bool
    encoding: str


@dataclass(frozen=True)
class AltitudeReading:
    """Height above take-off, metres, at ``stamp_ns`` (backend clock)."""

    seq: int
    stamp_ns: int
    z_m: float
    source: str


@dataclass
class Telemetry:
    """What a backend reports in one ``poll``.

    Attributes
    ----------
    frames : list of Frame
        New camera frames, oldest first.
    altitudes : list of AltitudeReading
        New altitude readings, oldest first.
    speed_body_mps : (2,) ndarray or None
        Newest measured horizontal ground velocity in body axes, if one came in.
    flying_state : str
        One of ``schemas.messages.FLYING_STATES``.
    battery_pct : float
    connected : bool
    truth : list of SimTruth
        Ground truth at each new frame (simulator only).
    video : list of VideoUnit
        The coded pictures the new frames were decoded from, every one handed to the
        decoder (also those whose frame was skipped), oldest first (bebop only).
    """

    frames: list[Frame] = field(default_factory=list)
    altitudes: list[AltitudeReading] = field(default_factory=list)
    speed_body_mps: NDArray[np.float64] | None = None
    flying_state: str = "unknown"
    battery_pct: float = 100.0
    connected: bool = False
    truth: list[SimTruth] = field(default_factory=list)
    video: list[VideoUnit] = field(default_factory=list)


class Backend(Protocol):
    """A vehicle the bridge can fly (see the module docstring)."""

    #: ``"sim"`` or ``"bebop"`` (``schemas.messages.BACKENDS``).
    name: str
    #: Intrinsics of the (rectified) stream, published on ``camera/info``.
    camera: CameraIntrinsics
    #: Identifies the camera on ``camera/info``.
    camera_id: str

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def clock_ns(self) -> int: ...

    def poll(self) -> Telemetry: ...

    def send_pcmd(self, pcmd: Pcmd) -> None: ...

    def takeoff(self) -> None: ...

    def land(self) -> None: ...

    def emergency(self) -> None: ...
