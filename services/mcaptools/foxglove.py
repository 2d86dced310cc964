"""Viewing messages Foxglove decodes: protobuf with the Foxglove schemas, via foxglove-sdk.

Foxglove does not decode msgpack, so the recorder adds viewing channels beside the raw
ones. Each builder below returns a ``foxglove.messages`` object of the foxglove-sdk
(the optional extra ``viz``): ``.encode()`` gives its protobuf bytes and
``get_schema()`` the ``protobuf`` schema (a ``FileDescriptorSet``) that the MCAP
schema record and a live channel carry. A JPEG is stored as it is (protobuf
``bytes``), not base64 as in the JSON views of older recordings.

Which message for what:

* camera and search frames: ``foxglove.CompressedImage`` (JPEG);
* detection and track overlays: ``foxglove.ImageAnnotations``;
* plot series (error norm, velocities, height): ``foxglove.JointStates``, the one
  Foxglove schema that is a stamped list of named numbers; each entry's ``name`` is
  the field and ``position`` its value, so a plot path reads
  ``.joints[:]{name=="error_norm"}.position``;
* the simulated vehicle's pose: ``foxglove.FrameTransform`` (``world`` to the vehicle);
* the landing phase and the vehicle state: ``foxglove.Log`` lines.

Pure: plain values in, messages out.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

try:
    from foxglove import messages as fgm
except ImportError as exc:  # the optional extra "viz"
    SDK_ERROR: str | None = (
        f"the viewing channels need foxglove-sdk (pip install -e '.[viz]'): {exc}"
    )
else:
    SDK_ERROR = None

#: Colours (RGBA in [0, 1]) for the overlays: circle, corners, track box.
CIRCLE_RGBA = (0.1, 0.9, 0.1, 1.0)
CORNER_RGBA = (1.0, 0.2, 0.2, 1.0)
TRACK_RGBA = (0.2, 0.6, 1.0, 1.0)
TRANSPARENT = (0.0, 0.0, 0.0, 0.0)
LABEL_BG_RGBA = (0.0, 0.0, 0.0, 0.5)

#: The frame of the simulator's world (helipad.geometry: x forward/north, y left, z up).
WORLD_FRAME = "world"


def time_of(stamp_ns: int) -> Any:
    """The ``foxglove.Timestamp`` of a nanosecond stamp (must be >= 0)."""
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return fgm.Timestamp(sec, nsec)


def _color(rgba: tuple[float, float, float, float]) -> Any:
    r, g, b, a = rgba
    return fgm.Color(r=r, g=g, b=b, a=a)


def _point(uv: Any) -> Any:
    return fgm.Point2(x=float(uv[0]), y=float(uv[1]))


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """JPEG bytes of a ``(H, W)`` mono or ``(H, W, 3)`` BGR uint8 image."""
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"image must be (H,W) or (H,W,3) uint8, got {image.dtype} {image.shape}")
    if not 1 <= quality <= 100:
        raise ValueError(f"quality must be in [1, 100], got {quality}")
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("image could not be JPEG-encoded")
    return buf.tobytes()


def compressed_image(data: bytes, stamp_ns: int, frame_id: str, fmt: str = "jpeg") -> Any:
    """A ``foxglove.CompressedImage`` of already compressed bytes."""
    if not isinstance(data, bytes | bytearray):
        raise TypeError(f"data must be bytes, got {type(data).__name__}")
    return fgm.CompressedImage(
        timestamp=time_of(stamp_ns), frame_id=frame_id, data=bytes(data), format=fmt
    )


def detection_annotations(center_uv: Any, radius_px: float, corners_uv: Any, stamp_ns: int) -> Any:
    """``foxglove.ImageAnnotations``: the circle, the 12 corners and their labels.

    Parameters
    ----------
    center_uv : (2,) array_like, pixels
    radius_px : float
    corners_uv : (12, 2) array_like, pixels, in label order 0..11 (paper section 3)
    stamp_ns : int
        Stamp of the frame the detection was computed on, so Foxglove draws it
        over that frame.
    """
    corners = np.asarray(corners_uv, dtype=np.float64).reshape(-1, 2)
    ts = time_of(stamp_ns)
    circle = fgm.CircleAnnotation(
        timestamp=ts,
        position=_point(center_uv),
        diameter=2.0 * float(radius_px),
        thickness=2.0,
        fill_color=_color(TRANSPARENT),
        outline_color=_color(CIRCLE_RGBA),
    )
    return fgm.ImageAnnotations(
        circles=[circle],
        points=[_corner_points(corners, ts)],
        texts=_corner_labels(corners, ts),
    )


def track_annotations(bbox_uv: Any, corners_uv: Any, status: str, stamp_ns: int) -> Any:
    """``foxglove.ImageAnnotations``: the track box, its 12 corners and its status.

    ``bbox_uv`` is ``(x, y, w, h)`` in pixels; ``corners_uv`` is ``(12, 2)``.
    Only the status text (always ``texts[0]``) is drawn unless ``status`` is
    ``"tracking"`` (the box and corners are zeros then, see ``schemas.Track``).
    """
    ts = time_of(stamp_ns)
    text_at: tuple[float, float] = (8.0, 20.0)
    points = []
    if status == "tracking":
        x, y, w, h = (float(v) for v in bbox_uv)
        box = ((x, y), (x + w, y), (x + w, y + h), (x, y + h))
        points.append(
            fgm.PointsAnnotation(
                timestamp=ts,
                type=fgm.PointsAnnotationType.LineLoop,
                points=[_point(p) for p in box],
                outline_color=_color(TRACK_RGBA),
                fill_color=_color(TRANSPARENT),
                thickness=2.0,
            )
        )
        points.append(_corner_points(np.asarray(corners_uv, dtype=np.float64).reshape(-1, 2), ts))
        text_at = (x, max(y - 4.0, 12.0))
    status_text = fgm.TextAnnotation(
        timestamp=ts,
        position=_point(text_at),
        text=str(status),
        font_size=14.0,
        text_color=_color(TRACK_RGBA),
        background_color=_color(LABEL_BG_RGBA),
    )
    return fgm.ImageAnnotations(circles=[], points=points, texts=[status_text])


def _corner_points(corners_uv: np.ndarray, ts: Any) -> Any:
    return fgm.PointsAnnotation(
        timestamp=ts,
        type=fgm.PointsAnnotationType.Points,
        points=[_point(p) for p in corners_uv],
        outline_color=_color(CORNER_RGBA),
        fill_color=_color(CORNER_RGBA),
        thickness=5.0,
    )


def _corner_labels(corners_uv: np.ndarray, ts: Any) -> list[Any]:
    # The label index is the paper's corner order (section 3); showing it makes a
    # half-turn or mislabelled set visible at a glance.
    return [
        fgm.TextAnnotation(
            timestamp=ts,
            position=_point((p[0] + 4.0, p[1] - 4.0)),
            text=str(i),
            font_size=12.0,
            text_color=_color(CORNER_RGBA),
            background_color=_color(LABEL_BG_RGBA),
        )
        for i, p in enumerate(corners_uv)
    ]


def plot_sample(fields: dict[str, Any], stamp_ns: int) -> Any:
    """``foxglove.JointStates`` of a message's finite numeric fields, by field name.

    Strings, bools, lists and the ``seq``/``stamp_ns`` counters are left out (not plot
    series); the stamp is the message's ``timestamp``.
    """
    joints = [
        fgm.JointState(name=name, position=float(value))
        for name, value in fields.items()
        if name not in ("seq", "stamp_ns")
        and isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
    ]
    return fgm.JointStates(timestamp=time_of(stamp_ns), joints=joints)


def frame_transform(
    child_frame_id: str,
    xyz_m: tuple[float, float, float],
    rpy_rad: tuple[float, float, float],
    stamp_ns: int,
) -> Any:
    """``foxglove.FrameTransform`` of a body in the world frame (roll, pitch, yaw: ZYX)."""
    x, y, z = (float(v) for v in xyz_m)
    if not all(math.isfinite(v) for v in (x, y, z, *rpy_rad)):
        raise ValueError(f"pose must be finite, got {xyz_m} {rpy_rad}")
    qx, qy, qz, qw = quaternion_of(*rpy_rad)
    return fgm.FrameTransform(
        timestamp=time_of(stamp_ns),
        parent_frame_id=WORLD_FRAME,
        child_frame_id=child_frame_id,
        translation=fgm.Vector3(x=x, y=y, z=z),
        rotation=fgm.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def quaternion_of(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of the rotation yaw about z, then pitch about y, then roll about x."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def log_line(name: str, message: str, stamp_ns: int, *, warning: bool = False) -> Any:
    """A ``foxglove.Log`` line (level info, or warning) from ``name``."""
    level = fgm.LogLevel.Warning if warning else fgm.LogLevel.Info
    return fgm.Log(timestamp=time_of(stamp_ns), level=level, message=message, name=name)


def schema_of(name: str) -> Any:
    """The ``foxglove.Schema`` (protobuf) of the Foxglove message type ``name``."""
    cls = (
        getattr(fgm, name.removeprefix("foxglove."), None) if name.startswith("foxglove.") else None
    )
    if cls is None or not hasattr(cls, "get_schema"):
        raise ValueError(f"not a Foxglove message type: {name!r}")
    return cls.get_schema()
