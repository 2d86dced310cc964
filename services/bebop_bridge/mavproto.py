"""MAVLink facts both ends of a link need: dialect, PX4/ArduPilot modes, frames, the target.

Shared by the bridge's ``mavlink`` backend and ``helipad fake-autopilot`` so the two cannot
disagree on a mode number or a frame convention. Messages are pymavlink's (dialect
``ardupilotmega``, which includes ``common``), sent as MAVLink 2.

Frames: our body frame is FLU (docs/architecture.md §3.3); MAVLink's body frames are FRD
(``MAV_FRAME_BODY_NED`` / ``BODY_OFFSET_NED``: x forward, y right, z down, heading-aligned),
so y, z and the yaw rate change sign. The local frame is NED with its origin at home.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's first import: MAVLink 2 framing
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

DIALECT = "ardupilotmega"

#: SET_POSITION_TARGET_LOCAL_NED.type_mask for "velocity + yaw rate only": position,
#: acceleration and yaw are ignored (bits 0-2, 6-8, 10), the yaw rate (bit 11) is used.
VELOCITY_YAW_RATE_MASK = (
    mav.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)
#: Bits that must be set (ignored) for a setpoint to be velocity-only (yaw rate may be either).
_VELOCITY_ONLY_REQUIRED = VELOCITY_YAW_RATE_MASK

#: PX4 main modes (px4_custom_mode.h) and AUTO sub-modes.
PX4_MAIN = {
    "MANUAL": 1,
    "ALTCTL": 2,
    "POSCTL": 3,
    "AUTO": 4,
    "ACRO": 5,
    "OFFBOARD": 6,
    "STABILIZED": 7,
}
PX4_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "PRECLAND": 9}
#: ArduCopter flight modes (the custom_mode numbers).
COPTER_MODES = {
    "STABILIZE": 0,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "BRAKE": 17,
}

#: Magic param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in the air (motors cut).
FORCE_DISARM = 21196.0


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 mode: main mode and AUTO sub-mode (0 when the main mode has none)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: main mode in byte 2, sub-mode in byte 3."""
        return (self.main << 16) | (self.sub << 24)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        return cls((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def name(self) -> str:
        main = {v: k for k, v in PX4_MAIN.items()}.get(self.main, f"MAIN{self.main}")
        if self.main != PX4_MAIN["AUTO"]:
            return main
        sub = {v: k for k, v in PX4_AUTO.items()}.get(self.sub, f"SUB{self.sub}")
        return f"AUTO.{sub}"


PX4_OFFBOARD = Px4Mode(PX4_MAIN["OFFBOARD"])
PX4_HOLD = Px4Mode(PX4_MAIN["AUTO"], PX4_AUTO["LOITER"])
PX4_TAKEOFF = Px4Mode(PX4_MAIN["AUTO"], PX4_AUTO["TAKEOFF"])
PX4_LAND = Px4Mode(PX4_MAIN["AUTO"], PX4_AUTO["LAND"])
PX4_PRECLAND = Px4Mode(PX4_MAIN["AUTO"], PX4_AUTO["PRECLAND"])
PX4_POSCTL = Px4Mode(PX4_MAIN["POSCTL"])


def parse_connect(text: str) -> str:
    """Check a ``--connect`` string (``udp:``, ``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``
    or a serial device ``/dev/tty...[,baud]``) and return it as pymavlink takes it.

    Raises
    ------
    ValueError
        Naming what is wrong with it.
    """
    s = text.strip()
    if not s:
        raise ValueError("connect: empty; give e.g. udp:127.0.0.1:14540 or /dev/ttyACM0,921600")
    scheme, sep, rest = s.partition(":")
    if sep and scheme in ("udp", "udpin", "udpout", "tcp", "tcpin"):
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"connect: {s!r} needs {scheme}:HOST:PORT, port in [1, 65535]")
        return s
    if s.startswith("/dev/") or s.upper().startswith("COM"):
        _, _, baud = s.partition(",")
        if baud and not baud.isdigit():
            raise ValueError(f"connect: baud rate of {s!r} is not a number")
        return s
    raise ValueError(
        f"connect: {s!r} is not udp:/udpin:/udpout:/tcp:/tcpin:HOST:PORT or a serial device"
    )


def open_link(connect: str, source_system: int, source_component: int) -> mavutil.mavfile:
    """A pymavlink connection (MAVLink 2, ardupilotmega) for ``connect``."""
    dev = parse_connect(connect)
    baud = 57600
    if dev.startswith("/dev/") or dev.upper().startswith("COM"):
        dev, _, b = dev.partition(",")
        baud = int(b) if b else 921600
    link = mavutil.mavlink_connection(
        dev,
        baud=baud,
        source_system=source_system,
        source_component=source_component,
        dialect=DIALECT,
        autoreconnect=True,
    )
    link.WIRE_PROTOCOL_VERSION = "2.0"
    return link


# -- frames ------------------------------------------------------------------------------


def flu_to_frd(v_flu: ArrayLike) -> NDArray[np.float64]:
    """(vx, vy, vz, yaw_rate) body FLU -> body FRD (y, z and the yaw rate change sign)."""
    v = np.asarray(v_flu, dtype=np.float64)
    return np.array([v[0], -v[1], -v[2], -v[3]])


def frd_to_flu(v_frd: ArrayLike) -> NDArray[np.float64]:
    """The inverse of ``flu_to_frd`` (the same sign flips)."""
    return flu_to_frd(v_frd)


def is_velocity_setpoint(type_mask: int) -> bool:
    """Whether a SET_POSITION_TARGET_LOCAL_NED type_mask asks for velocity (+ yaw rate) only."""
    return (type_mask & _VELOCITY_ONLY_REQUIRED) == _VELOCITY_ONLY_REQUIRED and not (
        type_mask & mav.POSITION_TARGET_TYPEMASK_VX_IGNORE
        or type_mask & mav.POSITION_TARGET_TYPEMASK_VY_IGNORE
        or type_mask & mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    )


# -- the pad as a landing target -----------------------------------------------------------


@dataclass(frozen=True)
class TargetFix:
    """Where the pad is, seen from one frame (LANDING_TARGET's content).

    Attributes
    ----------
    angle_x_rad, angle_y_rad : float
        Angular offset of the pad centre from the image centre: x to the right, y down
        the image (towards the tail with the camera's top to the nose).
    distance_m : float
        Line-of-sight distance camera -> pad centre.
    body_frd_m : (3,) ndarray
        The pad centre relative to the vehicle's centre, body FRD (heading-aligned), metres.
    yaw_in_image_rad : float
        Rotation of the pad's labelled corners relative to the pad model, seen in the
        image (modulo pi: the H is symmetric).
    """

    angle_x_rad: float
    angle_y_rad: float
    distance_m: float
    body_frd_m: NDArray[np.float64]
    yaw_in_image_rad: float


def target_fix(
    center_xy: ArrayLike,
    depth_m: float,
    *,
    camera_forward_m: float = 0.0,
    camera_right_m: float = 0.0,
    corners_xy: ArrayLike | None = None,
    model_corners_m: ArrayLike | None = None,
) -> TargetFix:
    """The pad as a landing target from its centre in normalised image coordinates.

    A nadir camera, image top towards the nose (docs/architecture.md §3.2): image x is body right,
    image y is body backwards. ``depth_m`` is the camera's height above the pad (the
    altitude the IBVS uses as Z), ``camera_forward_m`` and ``camera_right_m`` the camera's
    offset ahead of and to the right of the vehicle's centre: ``body_frd_m`` is the pad
    from the vehicle's centre (the angles stay the camera's own, as ArduPilot takes them
    with its ``PLND_CAM_POS_*``).
    """
    x, y = (float(c) for c in np.asarray(center_xy, dtype=np.float64)[:2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(depth_m) and depth_m > 0):
        raise ValueError(
            f"center_xy and depth_m must be finite, depth > 0; got {x}, {y}, {depth_m}"
        )
    body = np.array([camera_forward_m - y * depth_m, camera_right_m + x * depth_m, depth_m])
    yaw = 0.0
    if corners_xy is not None and model_corners_m is not None:
        yaw = _rotation_2d(
            np.asarray(model_corners_m, dtype=np.float64), np.asarray(corners_xy, dtype=np.float64)
        )
    return TargetFix(math.atan(x), math.atan(y), depth_m * math.sqrt(1 + x * x + y * y), body, yaw)


def _rotation_2d(model: NDArray[np.float64], seen: NDArray[np.float64]) -> float:
    """Angle of the best rotation taking ``model`` (N, 2) onto ``seen`` (N, 2), both centred."""
    a = model - model.mean(axis=0)
    b = seen - seen.mean(axis=0)
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    return math.atan2(cross, dot)


def body_to_ned(body_frd: ArrayLike, yaw_ned_rad: float) -> NDArray[np.float64]:
    """A heading-aligned body FRD vector in local NED axes (rotation by the yaw)."""
    b = np.asarray(body_frd, dtype=np.float64)
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    return np.array([c * b[0] - s * b[1], s * b[0] + c * b[1], b[2]])


def ned_to_body(ned: ArrayLike, yaw_ned_rad: float) -> NDArray[np.float64]:
    """The inverse of ``body_to_ned``."""
    return body_to_ned(ned, -yaw_ned_rad)


def yaw_quaternion(yaw_rad: float) -> list[float]:
    """(w, x, y, z) of a rotation by ``yaw_rad`` about the down axis."""
    return [math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]
