"""The IBVS service: tracks and altitude in, velocity commands and the landing out.

For every ``track`` message: the depth is the newest ``altitude`` stamped at or before the
track's frame (a short history is kept, so a late track still gets the altitude of its
own instant), the 12 corners are normalised with ``camera/info``, and
``helipad.landing.LandingController`` (4-DOF IBVS, paper section 5, plus the landing
phases) decides. The service publishes ``cmd/velocity`` and ``ibvs/status`` stamped with
the track's frame, and ``cmd/land`` once when the landing logic says so. The status also
names the newest altitude handled before the step, so a replay can feed the altitudes and
tracks in the order they were handled (log times race with the runner's order).

A track's frame is older than the moment it is served (video link, tracking). The
service's "now" is the newest stamp of the tracks and altitudes it has handled, passed
to the controller as the step's time: with ``compensate_delay`` the features are
predicted forward over that age along the commands already sent, and an altitude reading
that finds the newest features older than ``max_feature_age_s`` sends a hold
(``LandingController.idle``), stamped with those features' frame. The altitude comes at
5 Hz, so that "now" can lag the true one by up to 0.2 s and the age is under-estimated
by as much (a lower bound). A ``state``'s stamp is left out: which tracks it was
handed over before is not recorded (the status names the altitudes and tracks handled,
not the states), so with it "now" would depend on arrival order and a replay could not
reproduce the commands.

Only message stamps are used, never the wall clock, so a replay behaves like the live
run. The controller runs only while ``state`` says the vehicle is airborne; a new
take-off starts a fresh controller.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np

from helipad.camera import CameraIntrinsics
from helipad.landing import Decision, LandingController
from helipad.pad import DEFAULT_PAD
from helipad.reference import reference_from_pose
from helipad.servo_settings import ServoSettings
from schemas import (
    Altitude,
    CameraInfo,
    IbvsStatus,
    LandCommand,
    Track,
    VehicleState,
    VelocityCommand,
)
from schemas.io import service_io
from schemas.messages import AIRBORNE
from services.common.node import Node
from services.common.runner import serve
from services.common.settings import ServiceSettings

SERVICE = "ibvs"


@dataclass(frozen=True)
class IbvsSettings(ServoSettings, ServiceSettings):
    """Settings of the IBVS service: the servo and landing ones (``ServoSettings``, shared
    with ``helipad eval``) and these.

    Attributes
    ----------
    pad : str
        Pad profile name or YAML file (``services.padfile.load_pad``).
    altitude_history : int
        Altitude readings kept to match tracks to (5 Hz: 50 is 10 s).
    """

    pad: str = DEFAULT_PAD
    altitude_history: int = 50

    def __post_init__(self) -> None:
        super().__post_init__()  # ServoSettings', then ServiceSettings' checks
        if self.altitude_history < 1:
            raise ValueError(f"altitude_history: must be >= 1, got {self.altitude_history}")


class AltitudeHistory:
    """The last ``n`` altitude readings, looked up by stamp."""

    def __init__(self, n: int) -> None:
        self._items: deque[tuple[int, float]] = deque(maxlen=n)

    def add(self, stamp_ns: int, z_m: float) -> None:
        """Keep one reading (out-of-order readings are inserted in stamp order)."""
        if self._items and stamp_ns < self._items[-1][0]:
            items = sorted([*self._items, (stamp_ns, z_m)])
            self._items.clear()
            self._items.extend(items[-(self._items.maxlen or len(items)) :])
            return
        self._items.append((stamp_ns, z_m))

    def at(self, stamp_ns: int) -> tuple[int, float] | None:
        """The newest reading stamped at or before ``stamp_ns``, or None."""
        stamps = [s for s, _ in self._items]
        i = bisect.bisect_right(stamps, stamp_ns)
        return None if i == 0 else self._items[i - 1]


class IbvsService:
    """The service's logic on decoded messages (the shared runner feeds it)."""

    IO = service_io(SERVICE)

    def __init__(self, node: Node, settings: IbvsSettings) -> None:
        from services.padfile import load_pad

        self.node, self.settings = node, settings
        self.pad = load_pad(settings.pad)
        self._ibvs, self._landing = settings.ibvs_params(), settings.landing_params()
        self.altitudes = AltitudeHistory(settings.altitude_history)
        self.camera: CameraIntrinsics | None = None
        self.controller: LandingController | None = None
        self.flying_state = "unknown"
        self.land_sent = False
        #: The phase of the last decision, logged when it changes.
        self._last_phase: str = "-"
        self.now_ns: int | None = None  # the newest track or altitude stamp handled
        self._last_seq, self._last_stamp_ns = 0, 0  # the frame of the newest track stepped
        self._altitude_seq = -1  # the newest altitude handled, echoed in ibvs/status
        self._pub_vel = node.publisher("cmd/velocity", VelocityCommand)
        self._pub_status = node.publisher("ibvs/status", IbvsStatus)
        self._pub_land = node.publisher("cmd/land", LandCommand)

    def on_camera_info(self, info: CameraInfo) -> None:
        camera = info.to_intrinsics()
        if camera != self.camera:
            self.node.log.info("camera %s %dx%d", info.camera_id, info.width_px, info.height_px)
            self.camera = camera
            self.controller = None  # its reference and image bounds depend on the camera

    def on_state(self, state: VehicleState) -> None:
        if state.flying_state == "takingoff" and self.flying_state != "takingoff":
            self.controller, self.land_sent = None, False  # a new flight, a fresh controller
        self.flying_state = state.flying_state

    def on_altitude(self, alt: Altitude) -> Decision | None:
        """Keep the reading; if the newest features are now too old, send a hold (else None)."""
        self.altitudes.add(alt.stamp_ns, alt.z_m)
        self._altitude_seq = max(self._altitude_seq, alt.seq)
        self._saw(alt.stamp_ns)
        if (
            self.controller is None
            or self.flying_state not in AIRBORNE
            or self.land_sent
            or self.now_ns is None
        ):
            return None
        held = self.controller.idle(self.now_ns)
        if held is not None:
            vx, vy, vz, wz = (float(x) for x in np.asarray(held.v_body, dtype=np.float64))
            # It derives from the newest features: their frame's stamp and seq. (The step
            # time would be newer than the frames still in flight, and the bridge obeys
            # no command older than the last it obeyed.)
            hold = VelocityCommand(self._last_stamp_ns, self._last_seq, vx, vy, vz, wz)
            self._pub_vel.put(hold)
        return held

    def _saw(self, stamp_ns: int) -> None:
        self.now_ns = stamp_ns if self.now_ns is None else max(self.now_ns, int(stamp_ns))

    def on_track(self, track: Track) -> Decision | None:
        """Step the controller on one track; publish its outputs. None when not stepped."""
        if self.camera is None or self.flying_state not in AIRBORNE or self.land_sent:
            return None
        ctrl = self._controller(self.camera)
        reading = self.altitudes.at(track.stamp_ns)
        if reading is not None:
            ctrl.on_altitude(reading[0], max(0.0, reading[1]))
        xy = None
        if track.status == "tracking":
            xy = self.camera.normalise(track.corners_array())
        self._saw(track.stamp_ns)
        self._last_seq, self._last_stamp_ns = track.seq, track.stamp_ns
        decision = ctrl.step(track.stamp_ns, xy, now_ns=self.now_ns)
        if decision.phase != self._last_phase:  # what the landing did, readable in the log
            self.node.log.info(
                "phase %s -> %s: %s (frame %d)",
                self._last_phase,
                decision.phase,
                decision.reason or "-",
                track.seq,
            )
            self._last_phase = decision.phase
        vx, vy, vz, wz = (float(x) for x in np.asarray(decision.v_body, dtype=np.float64))
        self._pub_vel.put(VelocityCommand(track.stamp_ns, track.seq, vx, vy, vz, wz))
        self._pub_status.put(
            IbvsStatus(
                track.stamp_ns,
                track.seq,
                decision.phase,
                _finite(decision.error_norm),
                decision.metric,
                vx,
                vy,
                vz,
                wz,
                _finite(decision.gain),
                float(reading[1]) if reading is not None else 0.0,
                self._altitude_seq,
            )
        )
        if decision.land and not self.land_sent:
            self.land_sent = True
            self.node.log.info("land: %s (frame %d)", decision.reason, track.seq)
            self._pub_land.put(LandCommand(track.stamp_ns, decision.reason[:200]))
        return decision

    def _controller(self, camera: CameraIntrinsics) -> LandingController:
        if self.controller is None:
            st = self.settings
            # s* is the view with the drone's centre over the pad: the mount shifts it.
            ref = reference_from_pose(
                self.pad,
                camera,
                st.reference_altitude_m,
                float(np.radians(st.landing_yaw_deg)),
                mount=st.mount(),
            )
            self.controller = LandingController(ref, self._ibvs, self._landing, camera=camera)
        return self.controller


def _finite(x: float) -> float:
    # The wire forbids NaN; "not measured" (no features, not servoing) is sent as 0.
    return float(x) if np.isfinite(x) else 0.0


def run(node: Node, settings: IbvsSettings) -> None:
    """The IBVS process's logic: the service class under the shared runner (its table row
    hands over camera info, states and altitudes before the tracks)."""
    serve(node, IbvsService(node, settings), IbvsService.IO)
