"""The key-expression table: the single source of truth for what travels where.

Every key lives under ``helipad/<vehicle>/`` (docs/architecture.md §2.1). Services and
the recorder take their keys from :data:`KEYS` through :func:`key_expr`,
never from string literals, so renaming a key is a one-line change here.

``crosses_link`` marks the keys that may travel between the drone and the
ground station: small or rate-limited status, the search frames and the
detections. Raw frames, the camera's video, tracks, velocity commands and simulator truth stay on
board. ``rate_hz`` is nominal (0 means event-driven).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas.messages import (
    Altitude,
    BridgeStatus,
    CameraImage,
    CameraInfo,
    CameraVideo,
    Detection,
    EmergencyCommand,
    HoverCommand,
    IbvsStatus,
    LandCommand,
    Message,
    ResumeCommand,
    SearchFrame,
    SimTruth,
    TakeoffCommand,
    Track,
    VehicleState,
    VelocityCommand,
)

#: First chunk of every key.
ROOT = "helipad"
DEFAULT_VEHICLE = "bebop1"

# Vehicle and service names become one key chunk: no '/', no Zenoh wildcards
# or reserved characters ('*', '$', '?', '#'), no spaces.
_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}")


@dataclass(frozen=True)
class KeySpec:
    """One row of the key table.

    Attributes
    ----------
    name : str
        Key after ``helipad/<vehicle>/``, e.g. ``"camera/image"``.
    msg_type : type
        The message class carried on it.
    rate_hz : float
        Nominal publication rate; 0 for event-driven keys.
    recorded : bool
        Whether the recorder writes it to the run's MCAP.
    crosses_link : bool
        Whether it may cross the drone <-> ground station link.
    description : str
        One line for humans.
    """

    name: str
    msg_type: type[Message]
    rate_hz: float
    recorded: bool
    crosses_link: bool
    description: str


KEYS: tuple[KeySpec, ...] = (
    KeySpec("camera/image", CameraImage, 30.0, True, False, "raw frame from the bridge"),
    KeySpec(
        "camera/video",
        CameraVideo,
        30.0,
        True,
        False,
        "the camera's H.264 access units as the bridge decoded them (bebop backend)",
    ),
    KeySpec("camera/info", CameraInfo, 1.0, True, True, "image size and intrinsics"),
    KeySpec(
        "camera/search",
        SearchFrame,
        5.0,
        True,
        True,
        "JPEG frame for the detector, only while no helipad is tracked",
    ),
    KeySpec("altitude", Altitude, 5.0, True, True, "height above take-off (IBVS depth)"),
    KeySpec("state", VehicleState, 1.0, True, True, "flying state, battery, backend"),
    KeySpec(
        "bridge/status",
        BridgeStatus,
        1.0,
        True,
        True,
        "bridge health: safety state, latency, frames, command counters (and on every command)",
    ),
    KeySpec("detection", Detection, 5.0, True, True, "detector result on one search frame"),
    KeySpec("track", Track, 30.0, True, False, "tracker status, box and 12 ordered corners"),
    KeySpec("ibvs/status", IbvsStatus, 30.0, True, True, "IBVS phase, error, velocity, gain"),
    KeySpec("cmd/velocity", VelocityCommand, 30.0, True, False, "body-frame velocity set-point"),
    KeySpec("cmd/land", LandCommand, 0.0, True, True, "land now"),
    KeySpec("cmd/takeoff", TakeoffCommand, 0.0, True, True, "take off"),
    KeySpec("cmd/hover", HoverCommand, 0.0, True, True, "stop and HOLD position until resume"),
    KeySpec("cmd/resume", ResumeCommand, 0.0, True, True, "end a hover hold or emergency latch"),
    KeySpec(
        "cmd/emergency", EmergencyCommand, 0.0, True, True, "CUT THE MOTORS (the vehicle falls)"
    ),
    KeySpec("sim/truth", SimTruth, 30.0, True, False, "simulator ground truth (sim only)"),
)

_BY_NAME = {spec.name: spec for spec in KEYS}


def check_name(name: str, what: str = "vehicle") -> str:
    """Return ``name`` if it can be one key chunk, else raise ValueError."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ValueError(
            f"{what} must be 1-64 characters of letters, digits, '_', '.', '-' "
            f"(no '/', '*', '$', '?', '#'), got {name!r}"
        )
    return name


def spec_for(name: str) -> KeySpec:
    """The table row for a key name such as ``"camera/image"``."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"name: unknown key {name!r}; known: {sorted(_BY_NAME)}") from None


def spec_for_type(msg_type: type[Message]) -> KeySpec:
    """The (first) table row carrying ``msg_type``."""
    for spec in KEYS:
        if spec.msg_type is msg_type:
            return spec
    raise ValueError(f"msg_type: no key carries {msg_type!r}")


def key_expr(name: str, vehicle: str = DEFAULT_VEHICLE) -> str:
    """The full key, e.g. ``key_expr("camera/image") == "helipad/bebop1/camera/image"``."""
    check_name(vehicle)
    return f"{ROOT}/{vehicle}/{spec_for(name).name}"


def spec_for_key_expr(key: str) -> tuple[str, KeySpec]:
    """Parse a full key back into ``(vehicle, KeySpec)``.

    Raises
    ------
    ValueError
        If ``key`` is not ``helipad/<vehicle>/<name>`` for a name in the table.
    """
    if not isinstance(key, str):
        raise ValueError(f"key must be a string, got {type(key).__name__}")
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT:
        raise ValueError(f"key must look like '{ROOT}/<vehicle>/<name>', got {key!r}")
    vehicle = check_name(parts[1])
    if parts[2] not in _BY_NAME:
        raise ValueError(f"key: {parts[2]!r} is not in the key table ({key!r})")
    return vehicle, _BY_NAME[parts[2]]


def vehicle_wildcard(vehicle: str = DEFAULT_VEHICLE) -> str:
    """``helipad/<vehicle>/**``: everything one vehicle publishes (what the recorder records)."""
    return f"{ROOT}/{check_name(vehicle)}/**"


#: Every key of every vehicle.
ALL_VEHICLES_WILDCARD = f"{ROOT}/*/**"


def alive_key(vehicle: str, service: str) -> str:
    """The liveliness token of a service: ``helipad/<vehicle>/alive/<service>``."""
    return f"{ROOT}/{check_name(vehicle)}/alive/{check_name(service, 'service')}"


def alive_wildcard(vehicle: str = DEFAULT_VEHICLE) -> str:
    """``helipad/<vehicle>/alive/*``: the liveliness tokens of every service of a vehicle."""
    return f"{ROOT}/{check_name(vehicle)}/alive/*"


def parse_alive_key(key: str) -> tuple[str, str]:
    """Parse ``helipad/<vehicle>/alive/<service>`` into ``(vehicle, service)``."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) != 4 or parts[0] != ROOT or parts[2] != "alive":
        raise ValueError(f"key must look like '{ROOT}/<vehicle>/alive/<service>', got {key!r}")
    return check_name(parts[1]), check_name(parts[3], "service")
