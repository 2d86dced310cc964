"""Which viewing messages each raw message gets: shared by the recorder and the live view.

A *view* is ``(topic suffix, Foxglove message)``; its topic is ``view/<vehicle>/<suffix>``,
its bytes ``message.encode()`` (protobuf) and its schema ``message.get_schema()``. The
recorder writes views beside the raw channels of an MCAP file; ``services.viz`` serves
the same views live to Foxglove over WebSocket, so a recording and a live session look
the same in Foxglove, with the same layout (``config/foxglove-layout.json``).

Pure: decoded ``schemas`` messages in, messages out (the JPEG encoding of raw frames is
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
STATUS_KEY = "ibvs/status"
STATE_KEY = "state"
TRUTH_KEY = "sim/truth"
PLOT_KEYS = {
    STATUS_KEY: "ibvs_status",
    "cmd/velocity": "cmd_velocity",
    "altitude": "altitude",
    STATE_KEY: "state",
}

#: Every view's topic suffix and Foxglove schema name (what ``light_views`` and
#: ``camera_view`` can return), so a live server can advertise them all up front.
VIEW_SCHEMAS = {
    "camera": "foxglove.CompressedImage",
    "search": "foxglove.CompressedImage",
    "detection": "foxglove.ImageAnnotations",
    "track": "foxglove.ImageAnnotations",
    **{f"plot/{suffix}": "foxglove.JointStates" for suffix in PLOT_KEYS.values()},
    "phase": "foxglove.Log",
    "state": "foxglove.Log",
    "pose": "foxglove.FrameTransform",
}

#: The raw keys that have a view (the live view subscribes to exactly these).
VIEWED_KEYS = (CAMERA_KEY, SEARCH_KEY, DETECTION_KEY, TRACK_KEY, *PLOT_KEYS, TRUTH_KEY)


class View(NamedTuple):
    """One viewing message: topic suffix and the foxglove-sdk message."""

    suffix: str
    message: Any

    @property
    def schema_name(self) -> str:
        return VIEW_SCHEMAS[self.suffix]

    def encode(self) -> bytes:
        """The protobuf bytes of the message."""
        data: bytes = self.message.encode()
        return data

    def schema(self) -> Any:
        """The message's ``foxglove.Schema`` (encoding ``protobuf``, a FileDescriptorSet)."""
        return type(self.message).get_schema()


def view_topic(vehicle: str, suffix: str) -> str:
    """``view/<vehicle>/<suffix>``."""
    return f"{VIEW_PREFIX}/{vehicle}/{suffix}"


def light_views(name: str, msg: Any, vehicle: str) -> list[View]:
    """The views of a message on key ``name`` (none for a raw camera frame or no view).

    Raises ValueError/TypeError/AttributeError for a message that cannot be shown.
    """
    if name == SEARCH_KEY:
        fmt = getattr(msg, "format", "jpeg")
        return [View("search", foxglove.compressed_image(msg.data, msg.stamp_ns, "camera", fmt))]
    if name == DETECTION_KEY:
        if not msg.found:
            return []
        overlay = foxglove.detection_annotations(
            msg.center_uv, msg.radius_px, msg.corners_uv, msg.stamp_ns
        )
        return [View("detection", overlay)]
    if name == TRACK_KEY:
        overlay = foxglove.track_annotations(msg.bbox_uv, msg.corners_uv, msg.status, msg.stamp_ns)
        return [View("track", overlay)]
    if name == TRUTH_KEY:
        pose = foxglove.frame_transform(
            vehicle,
            (msg.drone_x_m, msg.drone_y_m, msg.drone_z_m),
            (msg.drone_roll_rad, msg.drone_pitch_rad, msg.drone_yaw_rad),
            msg.stamp_ns,
        )
        return [View("pose", pose)]
    out = []
    if name in PLOT_KEYS:
        sample = foxglove.plot_sample(message_fields(msg), msg.stamp_ns)
        out.append(View(f"plot/{PLOT_KEYS[name]}", sample))
    if name == STATUS_KEY:
        aborted = msg.phase == "aborted"
        out.append(
            View("phase", foxglove.log_line("ibvs", msg.phase, msg.stamp_ns, warning=aborted))
        )
    if name == STATE_KEY:
        # The message is the flying state alone, so the layout's state-transition row
        # shows one band per state; the battery is the plot entry above.
        line = msg.flying_state if msg.connected else f"{msg.flying_state} (not connected)"
        out.append(View("state", foxglove.log_line("state", line, msg.stamp_ns)))
    return out


def camera_view(msg: Any, jpeg_quality: int = 80) -> View:
    """A raw ``CameraImage`` as a JPEG ``foxglove.CompressedImage`` (costly: ~ms)."""
    jpeg = foxglove.encode_jpeg(msg.to_array(), jpeg_quality)
    return View("camera", foxglove.compressed_image(jpeg, msg.stamp_ns, "camera"))


def message_fields(msg: Any) -> dict[str, Any]:
    """The fields of a schemas dataclass as a dict (shallow)."""
    names = getattr(msg, "__dataclass_fields__", None)
    if names is None:
        raise TypeError(f"not a message dataclass: {type(msg).__name__}")
    return {n: getattr(msg, n) for n in names}
