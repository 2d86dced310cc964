"""ARSDK3 commands and events: one table of ids and argument formats, one codec.

A command's payload (inside an ARNetworkAL frame) is ``project u8, class u8,
command u16 LE`` followed by its arguments, little-endian; ``string`` is
NUL-terminated UTF-8 and ``enum`` travels as ``i32``.

Every id below is taken from Parrot's published ``arsdk-xml``
(github.com/Parrot-Developers/arsdk-xml, ``xml/ardrone3.xml`` and
``xml/common.xml``, master at "Ground SDK Tools 8.4 release"). The notation
``#P-C-M`` is the XML's own (project-class-command). FlatTrim and
FlatTrimChanged were dropped from master; their ids come from the same
repository's ``legacy-branch`` (the Bebop-era SDK), where ardrone3.xml lists
them with ``support="0901;090c;090e"`` (090c is the Bebop 2).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

# Argument type -> struct code ("s" is handled apart: NUL-terminated string).
_FORMATS = {
    "u8": "B",
    "i8": "b",
    "u16": "H",
    "i16": "h",
    "u32": "I",
    "i32": "i",
    "u64": "Q",
    "i64": "q",
    "float": "f",
    "double": "d",
    "enum": "i",
    "string": "s",
}

COMMAND_HEADER = struct.Struct("<BBH")


@dataclass(frozen=True)
class CommandDef:
    """One row of the table: a command or event and its arguments.

    Attributes
    ----------
    name : str
        ``Project.Class.Command`` as in the XML.
    project, klass, command : int
        The ids (u8, u8, u16).
    args : tuple of (str, str)
        ``(name, type)`` in wire order, type one of ``_FORMATS``.
    """

    name: str
    project: int
    klass: int
    command: int
    args: tuple[tuple[str, str], ...] = ()

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.project, self.klass, self.command)


def _d(name: str, ids: tuple[int, int, int], *args: tuple[str, str]) -> CommandDef:
    return CommandDef(name, ids[0], ids[1], ids[2], tuple(args))


# --- controller -> drone (ardrone3 project 1, common project 0) ------------------
# ardrone3.xml <project name="ardrone3" id="1">, <class name="Piloting" id="0">
FLAT_TRIM = _d("ARDrone3.Piloting.FlatTrim", (1, 0, 0))  # legacy-branch, #1-0-0
TAKE_OFF = _d("ARDrone3.Piloting.TakeOff", (1, 0, 1))  # #1-0-1
PCMD = _d(  # #1-0-2, buffer="NON_ACK", "sent each 50ms" by libARController
    "ARDrone3.Piloting.PCMD",
    (1, 0, 2),
    ("flag", "u8"),
    ("roll", "i8"),
    ("pitch", "i8"),
    ("yaw", "i8"),
    ("gaz", "i8"),
    ("timestampAndSeqNum", "u32"),
)
LANDING = _d("ARDrone3.Piloting.Landing", (1, 0, 3))  # #1-0-3
EMERGENCY = _d("ARDrone3.Piloting.Emergency", (1, 0, 4))  # #1-0-4, buffer="HIGH_PRIO"
# <class name="Camera" id="1">: Orientation #1-1-0 (i8 degrees), OrientationV2 #1-1-1 (float)
CAMERA_ORIENTATION = _d("ARDrone3.Camera.Orientation", (1, 1, 0), ("tilt", "i8"), ("pan", "i8"))
CAMERA_ORIENTATION_V2 = _d(
    "ARDrone3.Camera.OrientationV2", (1, 1, 1), ("tilt", "float"), ("pan", "float")
)
# <class name="PilotingSettings" id="2">: MaxAltitude #1-2-0 (m), MaxTilt #1-2-1 (degrees)
MAX_ALTITUDE = _d("ARDrone3.PilotingSettings.MaxAltitude", (1, 2, 0), ("current", "float"))
MAX_TILT = _d("ARDrone3.PilotingSettings.MaxTilt", (1, 2, 1), ("current", "float"))
# <class name="SpeedSettings" id="11">: MaxVerticalSpeed #1-11-0 (m/s),
# MaxRotationSpeed #1-11-1 (degrees/s)
MAX_VERTICAL_SPEED = _d("ARDrone3.SpeedSettings.MaxVerticalSpeed", (1, 11, 0), ("current", "float"))
MAX_ROTATION_SPEED = _d("ARDrone3.SpeedSettings.MaxRotationSpeed", (1, 11, 1), ("current", "float"))
# <class name="MediaStreaming" id="21">: VideoEnable #1-21-0 (u8 1 enable / 0 disable)
VIDEO_ENABLE = _d("ARDrone3.MediaStreaming.VideoEnable", (1, 21, 0), ("enable", "u8"))
# common.xml <project name="common" id="0">: Settings id=2 AllSettings #0-2-0,
# Common id=4 AllStates #0-4-0
ALL_SETTINGS = _d("Common.Settings.AllSettings", (0, 2, 0))
ALL_STATES = _d("Common.Common.AllStates", (0, 4, 0))

# --- drone -> controller ------------------------------------------------------------
# <class name="PilotingState" id="4">
FLAT_TRIM_CHANGED = _d("ARDrone3.PilotingState.FlatTrimChanged", (1, 4, 0))  # legacy-branch
FLYING_STATE_CHANGED = _d("ARDrone3.PilotingState.FlyingStateChanged", (1, 4, 1), ("state", "enum"))
POSITION_CHANGED = _d(  # #1-4-4, 500.0 when no GPS fix
    "ARDrone3.PilotingState.PositionChanged",
    (1, 4, 4),
    ("latitude", "double"),
    ("longitude", "double"),
    ("altitude", "double"),
)
SPEED_CHANGED = _d(  # #1-4-5, NED frame, m/s
    "ARDrone3.PilotingState.SpeedChanged",
    (1, 4, 5),
    ("speedX", "float"),
    ("speedY", "float"),
    ("speedZ", "float"),
)
ATTITUDE_CHANGED = _d(  # #1-4-6, radians
    "ARDrone3.PilotingState.AttitudeChanged",
    (1, 4, 6),
    ("roll", "float"),
    ("pitch", "float"),
    ("yaw", "float"),
)
ALTITUDE_CHANGED = _d(  # #1-4-8, metres above the take-off point
    "ARDrone3.PilotingState.AltitudeChanged", (1, 4, 8), ("altitude", "double")
)
_RANGE = (("current", "float"), ("min", "float"), ("max", "float"))
# <class name="PilotingSettingsState" id="6">, <class name="SpeedSettingsState" id="12">
MAX_ALTITUDE_CHANGED = _d("ARDrone3.PilotingSettingsState.MaxAltitudeChanged", (1, 6, 0), *_RANGE)
MAX_TILT_CHANGED = _d("ARDrone3.PilotingSettingsState.MaxTiltChanged", (1, 6, 1), *_RANGE)
MAX_VERTICAL_SPEED_CHANGED = _d(
    "ARDrone3.SpeedSettingsState.MaxVerticalSpeedChanged", (1, 12, 0), *_RANGE
)
MAX_ROTATION_SPEED_CHANGED = _d(
    "ARDrone3.SpeedSettingsState.MaxRotationSpeedChanged", (1, 12, 1), *_RANGE
)
# <class name="MediaStreamingState" id="22">: VideoEnableChanged #1-22-0
VIDEO_ENABLE_CHANGED = _d(
    "ARDrone3.MediaStreamingState.VideoEnableChanged", (1, 22, 0), ("enabled", "enum")
)
# <class name="CameraState" id="25">: OrientationV2 #1-25-2 (degrees)
CAMERA_ORIENTATION_V2_CHANGED = _d(
    "ARDrone3.CameraState.OrientationV2", (1, 25, 2), ("tilt", "float"), ("pan", "float")
)
# common.xml: SettingsState id=3 AllSettingsChanged #0-3-0; CommonState id=5
# AllStatesChanged #0-5-0, BatteryStateChanged #0-5-1 (u8 percent)
ALL_SETTINGS_CHANGED = _d("Common.SettingsState.AllSettingsChanged", (0, 3, 0))
ALL_STATES_CHANGED = _d("Common.CommonState.AllStatesChanged", (0, 5, 0))
BATTERY_STATE_CHANGED = _d("Common.CommonState.BatteryStateChanged", (0, 5, 1), ("percent", "u8"))

TABLE: tuple[CommandDef, ...] = (
    FLAT_TRIM,
    TAKE_OFF,
    PCMD,
    LANDING,
    EMERGENCY,
    CAMERA_ORIENTATION,
    CAMERA_ORIENTATION_V2,
    MAX_ALTITUDE,
    MAX_TILT,
    MAX_VERTICAL_SPEED,
    MAX_ROTATION_SPEED,
    VIDEO_ENABLE,
    ALL_SETTINGS,
    ALL_STATES,
    FLAT_TRIM_CHANGED,
    FLYING_STATE_CHANGED,
    POSITION_CHANGED,
    SPEED_CHANGED,
    ATTITUDE_CHANGED,
    ALTITUDE_CHANGED,
    MAX_ALTITUDE_CHANGED,
    MAX_TILT_CHANGED,
    MAX_VERTICAL_SPEED_CHANGED,
    MAX_ROTATION_SPEED_CHANGED,
    VIDEO_ENABLE_CHANGED,
    CAMERA_ORIENTATION_V2_CHANGED,
    ALL_SETTINGS_CHANGED,
    ALL_STATES_CHANGED,
    BATTERY_STATE_CHANGED,
)
BY_KEY: dict[tuple[int, int, int], CommandDef] = {c.key: c for c in TABLE}
assert len(BY_KEY) == len(TABLE), "duplicate ids in the command table"


class FlyingState(IntEnum):
    """``FlyingStateChanged.state`` (#1-4-1), values in the XML's order."""

    LANDED = 0
    TAKINGOFF = 1
    HOVERING = 2
    FLYING = 3
    LANDING = 4
    EMERGENCY = 5
    USERTAKEOFF = 6
    MOTOR_RAMPING = 7
    EMERGENCY_LANDING = 8


class VideoState(IntEnum):
    """``VideoEnableChanged.enabled`` (#1-22-0)."""

    ENABLED = 0
    DISABLED = 1
    ERROR = 2


# --- the codec ------------------------------------------------------------------------


def encode(cmd: CommandDef, *values: Any) -> bytes:
    """The payload of ``cmd`` with its arguments in wire order.

    Raises
    ------
    ValueError
        On a wrong number of arguments or a value out of its type's range.
    """
    if len(values) != len(cmd.args):
        raise ValueError(f"{cmd.name} takes {len(cmd.args)} arguments, got {len(values)}")
    out = bytearray(COMMAND_HEADER.pack(cmd.project, cmd.klass, cmd.command))
    for (arg_name, arg_type), value in zip(cmd.args, values, strict=True):
        code = _FORMATS[arg_type]
        if code == "s":
            text = str(value).encode("utf-8")
            if b"\0" in text:
                raise ValueError(f"{cmd.name}.{arg_name} must not contain NUL")
            out += text + b"\0"
            continue
        try:
            out += struct.pack("<" + code, value)
        except struct.error as exc:
            raise ValueError(f"{cmd.name}.{arg_name}={value!r} does not fit {arg_type}") from exc
    return bytes(out)


@dataclass(frozen=True)
class Decoded:
    """A decoded payload: the table row (None if unknown) and its arguments.

    Falsy when the payload could not be read (``reason`` says why).
    """

    cmd: CommandDef | None
    args: dict[str, Any]
    reason: str = ""

    def __bool__(self) -> bool:
        return self.cmd is not None and not self.reason

    @property
    def name(self) -> str:
        return self.cmd.name if self.cmd is not None else ""


def decode(payload: bytes) -> Decoded:
    """Read one command payload against the table, never raising on bad bytes."""
    if len(payload) < COMMAND_HEADER.size:
        return Decoded(None, {}, f"payload of {len(payload)} bytes is shorter than the header")
    key = COMMAND_HEADER.unpack_from(payload, 0)
    cmd = BY_KEY.get(key)
    if cmd is None:
        return Decoded(None, {}, f"unknown command {key[0]}-{key[1]}-{key[2]}")
    args: dict[str, Any] = {}
    offset = COMMAND_HEADER.size
    for arg_name, arg_type in cmd.args:
        code = _FORMATS[arg_type]
        if code == "s":
            end = payload.find(b"\0", offset)
            if end < 0:
                return Decoded(cmd, args, f"{cmd.name}.{arg_name}: string without NUL")
            args[arg_name] = payload[offset:end].decode("utf-8", errors="replace")
            offset = end + 1
            continue
        size = struct.calcsize("<" + code)
        if offset + size > len(payload):
            return Decoded(cmd, args, f"{cmd.name}.{arg_name}: truncated")
        (args[arg_name],) = struct.unpack_from("<" + code, payload, offset)
        offset += size
    # Newer firmware may append arguments; the XML only ever adds at the end.
    return Decoded(cmd, args)


# --- typed command builders (controller side) ----------------------------------------


def _percent(name: str, value: int) -> int:
    if isinstance(value, bool) or int(value) != value or not -100 <= value <= 100:
        raise ValueError(f"{name} must be an integer in [-100, 100], got {value!r}")
    return int(value)


def pcmd(flag: int, roll: int, pitch: int, yaw: int, gaz: int, timestamp_and_seq: int) -> bytes:
    """PCMD payload (#1-0-2). Percentages in [-100, 100]; flag 1 uses roll/pitch."""
    if flag not in (0, 1):
        raise ValueError(f"flag must be 0 or 1, got {flag!r}")
    return encode(
        PCMD,
        flag,
        _percent("roll", roll),
        _percent("pitch", pitch),
        _percent("yaw", yaw),
        _percent("gaz", gaz),
        timestamp_and_seq & 0xFFFFFFFF,
    )


def pcmd_timestamp_and_seq(time_ms: int, seq: int) -> int:
    """``timestampAndSeqNum``: time in ms in the low 24 bits, sequence in the high 8."""
    return ((seq & 0xFF) << 24) | (time_ms & 0xFFFFFF)


# --- typed events (drone side, parsed) -----------------------------------------------


@dataclass(frozen=True)
class FlyingStateEvent:
    state: FlyingState


@dataclass(frozen=True)
class AltitudeEvent:
    z_m: float  # above the take-off point


@dataclass(frozen=True)
class AttitudeEvent:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class SpeedEvent:
    """Velocity in NED (north, east, down), as the drone reports it."""

    north_mps: float
    east_mps: float
    down_mps: float


def speed_body_flu(speed: SpeedEvent, yaw_ned_rad: float) -> tuple[float, float]:
    """Horizontal ground velocity in body FLU axes ``(vx forward, vy left)``, m/s.

    ``yaw_ned_rad`` is ``AttitudeChanged.yaw`` (clockwise from north); the
    FLU yaw is its negative, world FLU is (north, west).
    """
    yaw_flu = -yaw_ned_rad
    vx_w, vy_w = speed.north_mps, -speed.east_mps
    c, s = math.cos(yaw_flu), math.sin(yaw_flu)
    return (c * vx_w + s * vy_w, -s * vx_w + c * vy_w)


@dataclass(frozen=True)
class BatteryEvent:
    percent: int


@dataclass(frozen=True)
class SettingEvent:
    """A ``*Changed`` setting report: current value and its allowed range."""

    name: str
    current: float
    min: float
    max: float


@dataclass(frozen=True)
class VideoStateEvent:
    state: VideoState


@dataclass(frozen=True)
class AllStatesEndEvent:
    pass


@dataclass(frozen=True)
class AllSettingsEndEvent:
    pass


@dataclass(frozen=True)
class OtherEvent:
    """A known row without a typed class (e.g. PositionChanged)."""

    name: str
    args: dict[str, Any]


DroneEvent = (
    FlyingStateEvent
    | AltitudeEvent
    | AttitudeEvent
    | SpeedEvent
    | BatteryEvent
    | SettingEvent
    | VideoStateEvent
    | AllStatesEndEvent
    | AllSettingsEndEvent
    | OtherEvent
)

_SETTINGS = {
    MAX_ALTITUDE_CHANGED.key: "max_altitude_m",
    MAX_TILT_CHANGED.key: "max_tilt_deg",
    MAX_VERTICAL_SPEED_CHANGED.key: "max_vertical_speed_mps",
    MAX_ROTATION_SPEED_CHANGED.key: "max_rotation_speed_dps",
}


def to_event(decoded: Decoded) -> DroneEvent | None:
    """The typed event of a decoded drone->controller payload, None if not an event."""
    if not decoded or decoded.cmd is None:
        return None
    key, a = decoded.cmd.key, decoded.args
    if key == FLYING_STATE_CHANGED.key:
        try:
            return FlyingStateEvent(FlyingState(a["state"]))
        except ValueError:
            return OtherEvent(decoded.name, a)
    if key == ALTITUDE_CHANGED.key:
        return AltitudeEvent(float(a["altitude"]))
    if key == ATTITUDE_CHANGED.key:
        return AttitudeEvent(float(a["roll"]), float(a["pitch"]), float(a["yaw"]))
    if key == SPEED_CHANGED.key:
        return SpeedEvent(float(a["speedX"]), float(a["speedY"]), float(a["speedZ"]))
    if key == BATTERY_STATE_CHANGED.key:
        return BatteryEvent(int(a["percent"]))
    if key in _SETTINGS:
        return SettingEvent(_SETTINGS[key], float(a["current"]), float(a["min"]), float(a["max"]))
    if key == VIDEO_ENABLE_CHANGED.key:
        try:
            return VideoStateEvent(VideoState(a["enabled"]))
        except ValueError:
            return OtherEvent(decoded.name, a)
    if key == ALL_STATES_CHANGED.key:
        return AllStatesEndEvent()
    if key == ALL_SETTINGS_CHANGED.key:
        return AllSettingsEndEvent()
    if decoded.cmd.project == 0 and decoded.cmd.klass in (2, 4):
        return None  # a controller -> drone command, not an event
    if decoded.cmd.project == 1 and decoded.cmd.klass in (0, 1, 2, 11, 21):
        return None
    return OtherEvent(decoded.name, dict(a))
