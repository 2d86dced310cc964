"""Viewing messages Foxglove decodes: JSON with the Foxglove JSON schemas.

Foxglove does not decode msgpack, so the recorder adds JSON channels beside
the raw ones. The schemas below are the published Foxglove JSON schemas,
rebuilt from their parts (``Time``, ``Point2``, ``Color``) with the same
titles, property names and types as
``github.com/foxglove/schemas/schemas/jsonschema/CompressedImage.json`` and
``.../ImageAnnotations.json`` (with its ``CircleAnnotation``,
``PointsAnnotation`` and ``TextAnnotation`` items). Binary fields are base64
strings in JSON, as those schemas declare (``contentEncoding: base64``).

Everything here is pure: functions take decoded messages (``schemas``
dataclasses) or plain values and return JSON-ready dicts.
"""

from __future__ import annotations

import base64
import json
from typing import Any

import cv2
import numpy as np

#: Foxglove's PointsAnnotationType values (ImageAnnotations.json, ``oneOf``).
POINTS = 1
LINE_LOOP = 2

#: Colours (RGBA in [0, 1]) for the overlays: circle, corners, track box.
CIRCLE_RGBA = (0.1, 0.9, 0.1, 1.0)
CORNER_RGBA = (1.0, 0.2, 0.2, 1.0)
TRACK_RGBA = (0.2, 0.6, 1.0, 1.0)
TRANSPARENT = (0.0, 0.0, 0.0, 0.0)
LABEL_BG_RGBA = (0.0, 0.0, 0.0, 0.5)


def _time_schema(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _point2_schema(description: str) -> dict[str, Any]:
    return {
        "title": "foxglove.Point2",
        "description": description,
        "type": "object",
        "properties": {
            "x": {"type": "number", "description": "x coordinate position"},
            "y": {"type": "number", "description": "y coordinate position"},
        },
    }


def _color_schema(description: str) -> dict[str, Any]:
    channels = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return {
        "title": "foxglove.Color",
        "description": description,
        "type": "object",
        "properties": {
            k: {"type": "number", "description": f"{name} value between 0 and 1"}
            for k, name in channels.items()
        },
    }


COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Timestamp of image"),
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed image data",
        },
        "format": {"type": "string", "description": "Image format (webp, jpeg, png)"},
    },
}

_POINTS_TYPE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PointsAnnotationType",
    "description": "Type of points annotation to draw",
    "oneOf": [
        {"title": "UNKNOWN", "const": 0},
        {"title": "POINTS", "const": 1},
        {"title": "LINE_LOOP", "const": 2},
        {"title": "LINE_STRIP", "const": 3},
        {"title": "LINE_LIST", "const": 4},
    ],
}

IMAGE_ANNOTATIONS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.ImageAnnotations",
    "description": "Array of annotations for a 2D image",
    "type": "object",
    "properties": {
        "circles": {
            "type": "array",
            "description": "Circle annotations",
            "items": {
                "title": "foxglove.CircleAnnotation",
                "type": "object",
                "properties": {
                    "timestamp": _time_schema("Timestamp of circle"),
                    "position": _point2_schema("Center of the circle (pixels)"),
                    "diameter": {"type": "number"},
                    "thickness": {"type": "number"},
                    "fill_color": _color_schema("Fill color"),
                    "outline_color": _color_schema("Outline color"),
                },
            },
        },
        "points": {
            "type": "array",
            "description": "Points annotations",
            "items": {
                "title": "foxglove.PointsAnnotation",
                "type": "object",
                "properties": {
                    "timestamp": _time_schema("Timestamp of annotation"),
                    "type": _POINTS_TYPE_SCHEMA,
                    "points": {
                        "type": "array",
                        "items": _point2_schema("A point in 2D image coordinates (pixels)"),
                    },
                    "outline_color": _color_schema("Outline color"),
                    "outline_colors": {
                        "type": "array",
                        "items": _color_schema("A color in RGBA format"),
                    },
                    "fill_color": _color_schema("Fill color"),
                    "thickness": {"type": "number"},
                },
            },
        },
        "texts": {
            "type": "array",
            "description": "Text annotations",
            "items": {
                "title": "foxglove.TextAnnotation",
                "type": "object",
                "properties": {
                    "timestamp": _time_schema("Timestamp of annotation"),
                    "position": _point2_schema("Bottom-left origin of the text (pixels)"),
                    "text": {"type": "string"},
                    "font_size": {"type": "number"},
                    "text_color": _color_schema("Text color"),
                    "background_color": _color_schema("Background fill color"),
                },
            },
        },
    },
}

#: Plot series (error norm, velocities, altitude): flat JSON numbers plus a
#: Foxglove-style timestamp, so Foxglove's plot panel reads ``.field`` paths.
PLOT_SCHEMA: dict[str, Any] = {
    "title": "helipad.PlotSample",
    "description": "Numeric fields of one message, for plotting",
    "type": "object",
    "properties": {"timestamp": _time_schema("Stamp of the source message")},
    "additionalProperties": {"type": ["number", "string", "boolean"]},
}

VIEW_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.CompressedImage": COMPRESSED_IMAGE_SCHEMA,
    "foxglove.ImageAnnotations": IMAGE_ANNOTATIONS_SCHEMA,
    "helipad.PlotSample": PLOT_SCHEMA,
}


def time_of(stamp_ns: int) -> dict[str, int]:
    """Foxglove ``time`` ``{sec, nsec}`` of a nanosecond stamp (must be >= 0)."""
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _color(rgba: tuple[float, float, float, float]) -> dict[str, float]:
    return dict(zip("rgba", rgba, strict=True))


def _point(uv: Any) -> dict[str, float]:
    return {"x": float(uv[0]), "y": float(uv[1])}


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


def compressed_image(data: bytes, stamp_ns: int, frame_id: str, fmt: str = "jpeg") -> dict:
    """A ``foxglove.CompressedImage`` message (data base64-encoded for JSON)."""
    return {
        "timestamp": time_of(stamp_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": fmt,
    }


def detection_annotations(center_uv: Any, radius_px: float, corners_uv: Any, stamp_ns: int) -> dict:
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
    circle = {
        "timestamp": ts,
        "position": _point(center_uv),
        "diameter": 2.0 * float(radius_px),
        "thickness": 2.0,
        "fill_color": _color(TRANSPARENT),
        "outline_color": _color(CIRCLE_RGBA),
    }
    return {
        "circles": [circle],
        "points": [_corner_points(corners, ts)],
        "texts": _corner_labels(corners, ts),
    }


def track_annotations(bbox_uv: Any, corners_uv: Any, status: str, stamp_ns: int) -> dict:
    """``foxglove.ImageAnnotations``: the track box, its 12 corners and its status.

    ``bbox_uv`` is ``(x, y, w, h)`` in pixels; ``corners_uv`` is ``(12, 2)``.
    Only the status text is drawn unless ``status`` is ``"tracking"`` (the box
    and corners are zeros then, see ``schemas.Track``).
    """
    ts = time_of(stamp_ns)
    text_at: tuple[float, float] = (8.0, 20.0)
    points = []
    if status == "tracking":
        x, y, w, h = (float(v) for v in bbox_uv)
        points.append(
            {
                "timestamp": ts,
                "type": LINE_LOOP,
                "points": [_point(p) for p in ((x, y), (x + w, y), (x + w, y + h), (x, y + h))],
                "outline_color": _color(TRACK_RGBA),
                "outline_colors": [],
                "fill_color": _color(TRANSPARENT),
                "thickness": 2.0,
            }
        )
        points.append(_corner_points(np.asarray(corners_uv, dtype=np.float64).reshape(-1, 2), ts))
        text_at = (x, max(y - 4.0, 12.0))
    status_text = {
        "timestamp": ts,
        "position": _point(text_at),
        "text": status,
        "font_size": 14.0,
        "text_color": _color(TRACK_RGBA),
        "background_color": _color(LABEL_BG_RGBA),
    }
    return {"circles": [], "points": points, "texts": [status_text]}


def _corner_points(corners_uv: np.ndarray, ts: dict[str, int]) -> dict:
    return {
        "timestamp": ts,
        "type": POINTS,
        "points": [_point(p) for p in corners_uv],
        "outline_color": _color(CORNER_RGBA),
        "outline_colors": [],
        "fill_color": _color(CORNER_RGBA),
        "thickness": 5.0,
    }


def _corner_labels(corners_uv: np.ndarray, ts: dict[str, int]) -> list[dict]:
    # The label index is the paper's corner order (section 3); showing it makes a
    # half-turn or mislabelled set visible at a glance.
    return [
        {
            "timestamp": ts,
            "position": _point((p[0] + 4.0, p[1] - 4.0)),
            "text": str(i),
            "font_size": 12.0,
            "text_color": _color(CORNER_RGBA),
            "background_color": _color(LABEL_BG_RGBA),
        }
        for i, p in enumerate(corners_uv)
    ]


def plot_sample(fields: dict[str, Any], stamp_ns: int) -> dict:
    """A ``helipad.PlotSample``: the numeric, string and bool fields of a message.

    Lists, bytes and nested values are left out (they are not plot series).
    """
    sample: dict[str, Any] = {"timestamp": time_of(stamp_ns)}
    for name, value in fields.items():
        plottable = isinstance(value, int | float) and bool(np.isfinite(value))
        if plottable or isinstance(value, bool | str):
            sample[name] = value
    return sample


def to_json_bytes(message: dict) -> bytes:
    """Compact JSON bytes (the ``json`` message encoding)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def schema_bytes(name: str) -> bytes:
    """The JSON schema text of a viewing schema, by its title."""
    return json.dumps(VIEW_SCHEMAS[name]).encode()
