"""The wire messages, one frozen dataclass per key of the key table.

Every message is checked when it is built (``__post_init__``): fields are
turned into their canonical Python types (``int``, ``float``, ``bool``,
``str``, ``bytes``, tuples of floats) and anything the contract forbids
raises :class:`~schemas.fields.InvalidMessage` naming the field. The decoder
builds messages through the same constructor, so a message that exists is a
valid message, whichever side made it.

Conventions: ``stamp_ns`` is the capture time of the camera frame or sensor
reading the message derives from; derived messages copy ``stamp_ns`` and
``seq`` of their source frame (docs/architecture.md §4.1). Units are in the names.
Image pixels ``uv`` are u right, v down, origin top-left; velocities are in
the body FLU frame; poses in the world frame of :mod:`helipad.geometry`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import CameraIntrinsics
from helipad.geometry import PadPose
from schemas.fields import (
    FieldSpec,
    InvalidMessage,
    bool_field,
    bytes_field,
    enum_field,
    float_field,
    int_field,
    mat_field,
    spec_of,
    str_field,
    vec_field,
)
from schemas.phases import PHASE_NAMES

#: Number of ordered H corners (paper section 3).
N_CORNERS = 12

#: Largest image side accepted on the wire, in pixels.
MAX_SIDE_PX = 8192

_KIB = 1024
_MIB = 1024 * 1024

# Size caps (encoded bytes). A string field is at most 256 chars (<= 1 KiB of
# UTF-8), so small messages fit in 4 KiB with room to spare.
_SMALL_MAX_BYTES = 4 * _KIB
_COMMAND_MAX_BYTES = 2 * _KIB


class Message:
    """Base of every wire message.

    Subclasses are frozen dataclasses with class attributes ``SCHEMA`` (the
    name on the wire, e.g. ``"helipad.CameraImage"``), ``VERSION`` and
    ``MAX_BYTES`` (largest accepted encoded payload).
    """

    SCHEMA: ClassVar[str]
    VERSION: ClassVar[int] = 1
    MAX_BYTES: ClassVar[int] = _SMALL_MAX_BYTES

    @classmethod
    def field_specs(cls) -> tuple[tuple[str, FieldSpec], ...]:
        """``(name, spec)`` of every field, in declaration (and wire) order."""
        cached = cls.__dict__.get("_field_specs")
        if cached is None:
            cached = tuple((f.name, spec_of(f)) for f in dataclasses.fields(cls))  # type: ignore[arg-type]
            cls._field_specs = cached  # type: ignore[attr-defined]
        return cached

    @classmethod
    def field_defaults(cls) -> dict[str, Any]:
        """Value of each field a payload may lack (added after the first writers)."""
        return {
            f.name: f.default
            for f in dataclasses.fields(cls)  # type: ignore[arg-type]
            if f.default is not dataclasses.MISSING
        }

    def __post_init__(self) -> None:
        for name, spec in self.field_specs():
            # frozen dataclass: canonicalise through object.__setattr__.
            object.__setattr__(self, name, spec.check(getattr(self, name), name))
        self._check_consistency()

    def _check_consistency(self) -> None:
        """Cross-field rules; raise InvalidMessage naming the field."""


def _stamp() -> Any:
    return int_field("capture time of the source frame or reading, ns", ge=0)


def _seq() -> Any:
    return int_field("sequence number of the source frame or reading", ge=0)


def _side(doc: str) -> Any:
    return int_field(doc, ge=1, le=MAX_SIDE_PX)


def _corners() -> Any:
    return mat_field("the 12 H corners in label order 0..11 (paper section 3), pixels", 12, 2)


IMAGE_ENCODINGS = ("mono8", "bgr8")
_CHANNELS = {"mono8": 1, "bgr8": 3}


@dataclass(frozen=True)
class CameraImage(Message):
    """A raw camera frame: row-major uint8 pixels, no padding."""

    SCHEMA: ClassVar[str] = "helipad.CameraImage"
    MAX_BYTES: ClassVar[int] = 32 * _MIB

    stamp_ns: int = _stamp()
    seq: int = _seq()
    width_px: int = _side("image width")
    height_px: int = _side("image height")
    encoding: str = enum_field("pixel layout: mono8 (gray) or bgr8 (OpenCV)", IMAGE_ENCODINGS)
    data: bytes = bytes_field("pixels, row-major, width*height*channels bytes")

    def _check_consistency(self) -> None:
        expected = self.width_px * self.height_px * _CHANNELS[self.encoding]
        if len(self.data) != expected:
            raise InvalidMessage(
                "data",
                f"{len(self.data)} bytes for {self.width_px}x{self.height_px} {self.encoding}, "
                f"expected {expected}",
            )

    @classmethod
    def from_array(cls, image: ArrayLike, stamp_ns: int, seq: int) -> CameraImage:
        """Wrap an ``(H, W)`` (mono8) or ``(H, W, 3)`` (bgr8) uint8 array."""
        arr = np.asarray(image)
        if arr.dtype != np.uint8:
            raise ValueError(f"image must be uint8, got {arr.dtype}")
        if arr.ndim == 2:
            encoding = "mono8"
        elif arr.ndim == 3 and arr.shape[2] == 3:
            encoding = "bgr8"
        else:
            raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {arr.shape}")
        h, w = arr.shape[:2]
        return cls(stamp_ns, seq, w, h, encoding, np.ascontiguousarray(arr).tobytes())

    def to_array(self) -> NDArray[np.uint8]:
        """The pixels as a read-only ``(H, W)`` or ``(H, W, 3)`` uint8 view (no copy)."""
        arr = np.frombuffer(self.data, dtype=np.uint8)
        if self.encoding == "mono8":
            return arr.reshape(self.height_px, self.width_px)
        return arr.reshape(self.height_px, self.width_px, 3)


@dataclass(frozen=True)
class CameraInfo(Message):
    """Image size and pinhole intrinsics of the (rectified) stream."""

    SCHEMA: ClassVar[str] = "helipad.CameraInfo"

    stamp_ns: int = _stamp()
    width_px: int = _side("image width")
    height_px: int = _side("image height")
    fx_px: float = float_field("focal length along u", ge=1e-9)
    fy_px: float = float_field("focal length along v", ge=1e-9)
    cx_px: float = float_field("principal point u")
    cy_px: float = float_field("principal point v")
    camera_id: str = str_field("which camera (e.g. 'bebop2-front', 'sim')")

    @classmethod
    def from_intrinsics(cls, camera: CameraIntrinsics, stamp_ns: int, camera_id: str) -> CameraInfo:
        return cls(
            stamp_ns,
            camera.width_px,
            camera.height_px,
            camera.fx_px,
            camera.fy_px,
            camera.cx_px,
            camera.cy_px,
            camera_id,
        )

    def to_intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(
            self.width_px, self.height_px, self.fx_px, self.fy_px, self.cx_px, self.cy_px
        )


VIDEO_FORMATS = ("h264",)
_ANNEXB_STARTS = (b"\x00\x00\x01", b"\x00\x00\x00\x01")


@dataclass(frozen=True)
class CameraVideo(Message):
    """One coded picture of the camera's H.264 stream, as the bridge decoded it.

    The bridge publishes every access unit it hands its decoder, in decoding order,
    before the frame decoded from it: ``camera/image`` number ``seq`` is exactly what
    decoding these units in order, to ``encoding``, gives (a unit the decoder makes
    no frame of leaves its ``seq`` unused). A recording keeps these instead of the
    raw frames, and a replay decodes them back into the same frames.
    """

    SCHEMA: ClassVar[str] = "helipad.CameraVideo"
    MAX_BYTES: ClassVar[int] = 8 * _MIB

    stamp_ns: int = _stamp()
    seq: int = int_field("seq of the camera/image decoded from it", ge=0)
    format: str = enum_field("codec of the bitstream", VIDEO_FORMATS)
    keyframe: bool = bool_field("whether it holds an IDR picture (decoding can start here)")
    encoding: str = enum_field("pixel layout the bridge decodes it to", IMAGE_ENCODINGS)
    data: bytes = bytes_field("the access unit, Annex-B (start codes before every NAL unit)")

    def _check_consistency(self) -> None:
        if not self.data.startswith(_ANNEXB_STARTS):
            raise InvalidMessage("data", "does not start with an Annex-B start code")


SEARCH_FORMATS = ("jpeg",)
_JPEG_SOI = b"\xff\xd8"


@dataclass(frozen=True)
class SearchFrame(Message):
    """A compressed, possibly downscaled frame sent to the detector while searching.

    Pixel coordinates found in it map back to the full frame by the factors
    ``source_width_px / width_px`` and ``source_height_px / height_px``.
    """

    SCHEMA: ClassVar[str] = "helipad.SearchFrame"
    MAX_BYTES: ClassVar[int] = 8 * _MIB

    stamp_ns: int = _stamp()
    seq: int = _seq()
    width_px: int = _side("width of the compressed image")
    height_px: int = _side("height of the compressed image")
    source_width_px: int = _side("width of the full frame it was made from")
    source_height_px: int = _side("height of the full frame it was made from")
    format: str = enum_field("compression format", SEARCH_FORMATS)
    data: bytes = bytes_field("the compressed image file")

    def _check_consistency(self) -> None:
        if not self.data.startswith(_JPEG_SOI):
            raise InvalidMessage("data", "does not start with a JPEG start-of-image marker")

    @property
    def scale_to_source(self) -> tuple[float, float]:
        """``(sx, sy)``: multiply this image's ``uv`` by these to get full-frame pixels."""
        return self.source_width_px / self.width_px, self.source_height_px / self.height_px


ALTITUDE_SOURCES = ("sonar", "baro", "fused", "sim", "rangefinder", "local_position")


@dataclass(frozen=True)
class Altitude(Message):
    """Height above take-off (the IBVS depth Z of all 12 points, paper section 6)."""

    SCHEMA: ClassVar[str] = "helipad.Altitude"

    stamp_ns: int = _stamp()
    seq: int = _seq()
    z_m: float = float_field("height above take-off")
    source: str = enum_field("sensor it came from", ALTITUDE_SOURCES)


FLYING_STATES = ("landed", "takingoff", "hovering", "flying", "landing", "emergency", "unknown")
#: The flying states in which the vehicle is in the air and obeys velocity commands.
AIRBORNE = ("hovering", "flying")
BACKENDS = ("sim", "bebop", "mavlink")


@dataclass(frozen=True)
class VehicleState(Message):
    """The bridge's view of the vehicle."""

    SCHEMA: ClassVar[str] = "helipad.VehicleState"

    stamp_ns: int = _stamp()
    flying_state: str = enum_field("flying state as the vehicle reports it", FLYING_STATES)
    battery_pct: float = float_field("battery charge, percent", ge=0.0, le=100.0)
    backend: str = enum_field("which backend the bridge drives", BACKENDS)
    connected: bool = bool_field("whether the bridge currently hears the vehicle")


#: What the bridge's safety gate lets the vehicle fly (``services.bebop_bridge.safety``).
SAFETY_STATES = (
    "obeying",  # a fresh velocity command is flown
    "hover_no_command",  # no velocity command since start, take-off, landing or resume
    "hover_watchdog",  # no velocity command for watchdog_s of wall time
    "hover_ibvs_lost",  # the ibvs liveliness token is gone
    "hover_operator",  # an operator hover HOLD, until cmd/resume
    "emergency",  # motors cut; nothing is flown until cmd/resume
)
#: The commands the bridge reports in ``BridgeStatus.last_command`` ("none" before any).
BRIDGE_COMMANDS = ("none", "takeoff", "land", "hover", "resume", "emergency")


def _count(doc: str) -> Any:
    return int_field(doc, ge=0)


@dataclass(frozen=True)
class BridgeStatus(Message):
    """The bridge's health and what its safety gate is doing, once a second and on change.

    Published at 1 Hz, at once after every command on ``cmd/takeoff``, ``cmd/land``,
    ``cmd/hover``, ``cmd/resume`` and ``cmd/emergency`` (so an operator sees it
    acknowledged) and when the flying state changes. Counters are totals since the
    bridge started.

    Latency is frame availability -> velocity command received by the bridge, on the
    backend's clock: a frame is stamped when it becomes available to the bridge (the
    real Bebop: when the decoded frame arrives; the simulator: when it is rendered),
    so the simulator's render time is not in it and is reported on its own
    (``render_p50_ms``, ``render_p95_ms``; 0 for backends that do not render).
    """

    SCHEMA: ClassVar[str] = "helipad.BridgeStatus"

    stamp_ns: int = int_field("when it was published, on the backend's clock, ns", ge=0)
    backend: str = enum_field("which backend the bridge drives", BACKENDS)
    connected: bool = bool_field("whether the bridge currently hears the vehicle")
    flying_state: str = enum_field("flying state as the vehicle reports it", FLYING_STATES)
    safety_state: str = enum_field("what the safety gate lets the vehicle fly", SAFETY_STATES)
    hover_reason: str = str_field("why the gate hovers the vehicle, '' while obeying")
    latency_p50_ms: float = float_field(
        "median frame -> velocity command latency, ms (0 when latency_count is 0)"
    )
    latency_p95_ms: float = float_field("95th percentile of the same latency, ms")
    latency_p99_ms: float = float_field("99th percentile of the same latency, ms")
    latency_count: int = _count("velocity commands the latency is computed over")
    render_p50_ms: float = float_field(
        "median time to render a frame, ms (simulator only, else 0)", ge=0.0
    )
    render_p95_ms: float = float_field("95th percentile of the render time, ms", ge=0.0)
    frames_published: int = _count("camera frames published")
    frames_skipped: int = _count("camera frames the backend skipped (late, never queued)")
    commands_accepted: int = _count("velocity commands accepted by the safety gate")
    commands_rejected: int = _count("velocity commands rejected as malformed")
    commands_clamped: int = _count("accepted velocity commands clamped to the limits")
    commands_held: int = _count(
        "velocity commands received but not obeyed (operator hold or emergency)"
    )
    watchdog_trips: int = _count("times the 300 ms watchdog hovered the vehicle")
    ibvs_lost: int = _count("times the ibvs liveliness token vanished")
    undecodable: int = _count("undecodable messages on the keys the bridge reads")
    last_command: str = enum_field(
        "last command handled on cmd/takeoff|land|hover|resume|emergency, 'none' if none",
        BRIDGE_COMMANDS,
    )
    last_command_stamp_ns: int = int_field(
        "stamp_ns of that command as its sender set it, 0 if none", ge=0
    )
    last_command_accepted: bool = bool_field(
        "whether it was carried out (a take-off during an emergency latch is refused)"
    )


_ZERO_CORNERS = ((0.0, 0.0),) * N_CORNERS


@dataclass(frozen=True)
class Detection(Message):
    """Result of the detector on one search frame (paper sections 2-3).

    ``stamp_ns``/``seq`` name the frame it was computed on, so the tracker can
    initialise on that frame and catch up. Coordinates are full-frame pixels
    (already mapped back from the search frame's scale). When ``found`` is
    false the geometry fields are present but meaningless and producers write
    zeros (:meth:`not_found`); consumers must test ``found`` first.
    """

    SCHEMA: ClassVar[str] = "helipad.Detection"

    stamp_ns: int = _stamp()
    seq: int = _seq()
    found: bool = bool_field("whether a helipad passed every check")
    center_uv: tuple[float, float] = vec_field("circle centre, pixels", 2)
    radius_px: float = float_field("circle radius", ge=0.0)
    corners_uv: tuple[tuple[float, float], ...] = _corners()
    diag_offset: float = float_field(
        "distance of the outer corners' diagonal intersection from the centre / radius "
        "(paper section 2.4, < 8.25 %)",
        ge=0.0,
    )
    centroid_offset: float = float_field(
        "distance of the H centroid from the centre / radius (paper section 2.4, < 8.25 %)",
        ge=0.0,
    )
    area_ratio: float = float_field("H area / circle area (paper section 2.4, 0.2-0.4)", ge=0.0)
    half_turn: bool = bool_field("which of the two half-turn-symmetric labellings was chosen")
    detect_ms: float = float_field("detector compute time, milliseconds", ge=0.0)

    @classmethod
    def not_found(cls, stamp_ns: int, seq: int, detect_ms: float) -> Detection:
        """A negative result, geometry zeroed."""
        return cls(
            stamp_ns, seq, False, (0.0, 0.0), 0.0, _ZERO_CORNERS, 0.0, 0.0, 0.0, False, detect_ms
        )

    @property
    def checks(self) -> dict[str, float]:
        """The elimination-check values under the names ``helipad.detect`` uses."""
        return {
            "diag_offset": self.diag_offset,
            "centroid_offset": self.centroid_offset,
            "area_ratio": self.area_ratio,
        }

    def corners_array(self) -> NDArray[np.float64]:
        """``corners_uv`` as a ``(12, 2)`` float64 array."""
        return np.array(self.corners_uv, dtype=np.float64)


TRACK_STATUSES = ("tracking", "lost", "searching")


@dataclass(frozen=True)
class Track(Message):
    """Tracker output for one frame (paper section 4).

    ``bbox_uv`` and ``corners_uv`` are meaningful only while ``status`` is
    ``"tracking"``; otherwise producers write zeros. ``detection_seq`` is the
    frame seq of the detection the current track started from, -1 if none.
    """

    SCHEMA: ClassVar[str] = "helipad.Track"

    stamp_ns: int = _stamp()
    seq: int = _seq()
    status: str = enum_field("tracking state", TRACK_STATUSES)
    reason: str = str_field("why the status is what it is (e.g. 'area check failed')")
    bbox_uv: tuple[float, float, float, float] = vec_field(
        "tracked box (x, y, w, h), pixels, top-left corner and size", 4
    )
    corners_uv: tuple[tuple[float, float], ...] = _corners()
    detection_seq: int = int_field(
        "frame seq of the detection this track started from, -1 if none", ge=-1
    )

    def corners_array(self) -> NDArray[np.float64]:
        """``corners_uv`` as a ``(12, 2)`` float64 array."""
        return np.array(self.corners_uv, dtype=np.float64)


IBVS_PHASES = PHASE_NAMES


@dataclass(frozen=True)
class IbvsStatus(Message):
    """What the IBVS controller did on one frame (paper section 5)."""

    SCHEMA: ClassVar[str] = "helipad.IbvsStatus"

    stamp_ns: int = _stamp()
    seq: int = _seq()
    phase: str = enum_field("landing phase", IBVS_PHASES)
    error_norm: float = float_field("norm of the feature error e = s - s*", ge=0.0)
    error_metric: str = str_field("how error_norm is computed, e.g. 'l2_norm_normalised_xy'")
    vx_mps: float = float_field("commanded body forward velocity")
    vy_mps: float = float_field("commanded body left velocity")
    vz_mps: float = float_field("commanded body up velocity")
    yaw_rate_radps: float = float_field("commanded yaw rate, counter-clockwise from above")
    gain: float = float_field("gain lambda used on this frame", ge=0.0)
    z_m: float = float_field("depth Z used for the interaction matrix (altitude)")
    altitude_seq: int = int_field(
        "seq of the newest altitude handled before this step, -1: none yet (or not recorded)",
        ge=-1,
        default=-1,
    )


@dataclass(frozen=True)
class VelocityCommand(Message):
    """Body-frame (FLU) velocity set-point for the bridge."""

    SCHEMA: ClassVar[str] = "helipad.VelocityCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = int_field("capture time of the frame the command was computed from, ns", ge=0)
    seq: int = _seq()
    vx_mps: float = float_field("forward velocity")
    vy_mps: float = float_field("left velocity")
    vz_mps: float = float_field("up velocity")
    yaw_rate_radps: float = float_field("yaw rate, counter-clockwise seen from above")


def _command_reason() -> Any:
    return str_field("why the command was issued (e.g. 'error below threshold', 'operator')")


@dataclass(frozen=True)
class LandCommand(Message):
    """Land now."""

    SCHEMA: ClassVar[str] = "helipad.LandCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = _stamp()
    reason: str = _command_reason()


@dataclass(frozen=True)
class TakeoffCommand(Message):
    """Take off and hover."""

    SCHEMA: ClassVar[str] = "helipad.TakeoffCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = _stamp()
    reason: str = _command_reason()


@dataclass(frozen=True)
class HoverCommand(Message):
    """Stop moving and HOLD position (PCMD flag 0) until a ``ResumeCommand``.

    Velocity commands cannot end the hold (the controller sends 30 a second); only
    ``cmd/resume`` does. Land and emergency still win over it.
    """

    SCHEMA: ClassVar[str] = "helipad.HoverCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = _stamp()
    reason: str = _command_reason()


def _operator_stamp() -> Any:
    return int_field("when the sender issued it, its wall clock, ns", ge=0)


@dataclass(frozen=True)
class ResumeCommand(Message):
    """End an operator hover hold (and an emergency latch).

    Velocity commands are obeyed again from the next one received after it; the one
    flown before the hold is never resumed.
    """

    SCHEMA: ClassVar[str] = "helipad.ResumeCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = _operator_stamp()
    reason: str = _command_reason()


@dataclass(frozen=True)
class EmergencyCommand(Message):
    """CUT THE MOTORS NOW: the vehicle falls from where it is.

    DANGER: a Bebop 2 stops its propellers at once and drops; from a few metres it
    breaks, and it falls on whatever is below. Use it only when flying on is worse
    (about to hit someone); ``cmd/hover`` or ``cmd/land`` is almost always the right
    command. The bridge latches it: no velocity command and no take-off are obeyed
    until a ``cmd/resume``.
    """

    SCHEMA: ClassVar[str] = "helipad.EmergencyCommand"
    MAX_BYTES: ClassVar[int] = _COMMAND_MAX_BYTES

    stamp_ns: int = _operator_stamp()
    reason: str = _command_reason()


@dataclass(frozen=True)
class SimTruth(Message):
    """Ground truth from the simulator, world frame of :mod:`helipad.geometry`."""

    SCHEMA: ClassVar[str] = "helipad.SimTruth"

    stamp_ns: int = _stamp()
    seq: int = _seq()
    drone_x_m: float = float_field("drone position x (forward/north)")
    drone_y_m: float = float_field("drone position y (left)")
    drone_z_m: float = float_field("drone height above the pad plane")
    drone_roll_rad: float = float_field("drone roll, positive right side down")
    drone_pitch_rad: float = float_field("drone pitch, positive nose down")
    drone_yaw_rad: float = float_field("drone yaw, counter-clockwise from above")
    drone_vx_mps: float = float_field("drone world velocity x")
    drone_vy_mps: float = float_field("drone world velocity y")
    drone_vz_mps: float = float_field("drone world velocity z")
    pad_x_m: float = float_field("pad centre x")
    pad_y_m: float = float_field("pad centre y")
    pad_yaw_rad: float = float_field("pad yaw, counter-clockwise from above")

    def pad_pose(self) -> PadPose:
        return PadPose(self.pad_x_m, self.pad_y_m, self.pad_yaw_rad)


#: Every message type, in the order of the key table (``schemas.keys.KEYS``).
MESSAGE_TYPES: tuple[type[Message], ...] = (
    CameraImage,
    CameraVideo,
    CameraInfo,
    SearchFrame,
    Altitude,
    VehicleState,
    BridgeStatus,
    Detection,
    Track,
    IbvsStatus,
    VelocityCommand,
    LandCommand,
    TakeoffCommand,
    HoverCommand,
    ResumeCommand,
    EmergencyCommand,
    SimTruth,
)

#: Message type by its wire ``schema`` name.
BY_SCHEMA: dict[str, type[Message]] = {t.SCHEMA: t for t in MESSAGE_TYPES}


def corners_from_array(corners_uv: ArrayLike) -> tuple[tuple[float, float], ...]:
    """A ``(12, 2)`` array as the nested tuple the messages hold."""
    arr = np.asarray(corners_uv, dtype=np.float64)
    if arr.shape != (N_CORNERS, 2):
        raise ValueError(f"corners_uv must have shape (12, 2), got {arr.shape}")
    return tuple((float(u), float(v)) for u, v in arr)
