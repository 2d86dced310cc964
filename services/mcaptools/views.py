"""Which viewing message each raw message gets: shared by the recorder and the live view.

A *view* is ``(topic suffix, Foxglove schema name, JSON-ready body)``; its topic is
``view/<vehicle>/<suffix>``. The recorder writes views beside the raw channels of an
MCAP file; ``services.viz`` serves the same views live to Foxglove over WebSocket, so
a recording and a live session look the same in Foxglove.

Pure: decoded ``schemas`` messages in, dicts out (the JPEG encoding of raw frames is
the costly part, done by :func:`camera_view` where the caller chooses the thread).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from services.mcaptools import foxglove

#: Topic prefix of the viewing channels (not a Zenoh key: replay never republishes them).
VIEW_PREFIX = "view"

#: Key names (schemas.keys) whose messages get a viewing message.
CAMERA_KEY = "camera/image"
SEARCH_KEY = "camera/search"
DETECTION_KEY = "detection"
TRACK_KEY = "track"
PLOT_KEYS = {"ibvs/status": "ibvs_status", "cmd/velocity": "cmd_velocity", "altitude": "altitude"}


#: Every view's topic suffix and Foxglove schema name (what ``light_view`` and
#: ``camera_view`` can return), so a live server can advertise them all up front.
VIEW_SCHEMAS = {
    "camera": "foxglove.CompressedImage",
    "search": "foxglove.CompressedImage",
    "detection": "foxglove.ImageAnnotations",
    "track": "foxglove.ImageAnnotations",
    **{f"plot/{suffix}": "helipad.PlotSample" for suffix in PLOT_KEYS.values()},
}


class View(NamedTuple):
    """One viewing message: topic suffix, Foxglove schema name, JSON-ready body."""

    suffix: str
    schema_name: str
    body: dict[str, Any]


def view_topic(vehicle: str, suffix: str) -> str:
    """``view/<vehicle>/<suffix>``."""
    return f"{VIEW_PREFIX}/{vehicle}/{suffix}"


def light_view(name: str, msg: Any) -> View | None:
    """The view of a message on key ``name``, or None (no view, or a raw camera frame).

    Raises ValueError/TypeError/AttributeError for a message that cannot be shown.
    """
    if name == SEARCH_KEY:
        fmt = getattr(msg, "format", "jpeg")
        return _view("search", foxglove.compressed_image(msg.data, msg.stamp_ns, "camera", fmt))
    if name == DETECTION_KEY:
        if not msg.found:
            return None
        return _view(
            "detection",
            foxglove.detection_annotations(
                msg.center_uv, msg.radius_px, msg.corners_uv, msg.stamp_ns
            ),
        )
    if name == TRACK_KEY:
        return _view(
            "track",
            foxglove.track_annotations(msg.bbox_uv, msg.corners_uv, msg.status, msg.stamp_ns),
        )
    if name in PLOT_KEYS:
        return _view(
            f"plot/{PLOT_KEYS[name]}", foxglove.plot_sample(message_fields(msg), msg.stamp_ns)
        )
    return None


def camera_view(msg: Any, jpeg_quality: int = 80) -> View:
    """A raw ``CameraImage`` as a JPEG ``foxglove.CompressedImage`` (costly: ~ms)."""
    jpeg = foxglove.encode_jpeg(msg.to_array(), jpeg_quality)
    return _view("camera", foxglove.compressed_image(jpeg, msg.stamp_ns, "camera"))


def _view(suffix: str, body: dict[str, Any]) -> View:
    return View(suffix, VIEW_SCHEMAS[suffix], body)


def message_fields(msg: Any) -> dict[str, Any]:
    """The fields of a schemas dataclass as a dict (shallow)."""
    names = getattr(msg, "__dataclass_fields__", None)
    if names is None:
        raise TypeError(f"not a message dataclass: {type(msg).__name__}")
    return {n: getattr(msg, n) for n in names}
