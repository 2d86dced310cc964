"""One camera view of a recording with its overlays, drawn as Foxglove draws it.

``helipad report`` shows, beside its plots, the frame of the last tracked moment as
the viewing channels carry it: the ``view/<vehicle>/camera`` JPEG with the
``.../detection`` and ``.../track`` annotations of the same stamp drawn over it.
The channels are read with :class:`viewread.ViewReader`, so a recording with JSON
views (older) and one with protobuf views draw the same picture.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Message

from services.mcaptools import views
from services.mcaptools.recover import ScanState, scan
from services.mcaptools.viewread import ViewFormatError, ViewReader

#: Foxglove's PointsAnnotationType values drawn here.
POINTS, LINE_LOOP = 1, 2
OVERLAYS = ("detection", "track")


@dataclass
class ViewShot:
    """What :func:`view_shot` found: the image (None when it found none) and why not."""

    image: np.ndarray | None
    stamp_ns: int
    overlays: list[str] = field(default_factory=list)
    formats: Counter[str] = field(default_factory=Counter)
    errors: int = 0
    why_not: str | None = None


def view_shot(path: str | os.PathLike[str], vehicle: str, stamp_ns: int) -> ViewShot:
    """The camera view of ``vehicle`` at ``stamp_ns`` with the overlays of that stamp.

    ``formats`` counts the viewing channels' message encodings (``json``,
    ``protobuf``); undecodable payloads are counted in ``errors`` and skipped.
    """
    wanted = {views.view_topic(vehicle, s): s for s in ("camera", *OVERLAYS)}
    state = ScanState(os.fspath(path))
    reader = ViewReader()
    channels: dict[int, Channel] = {}
    shot = ViewShot(None, stamp_ns)
    found: dict[str, dict[str, Any]] = {}
    for record in scan(path, state):
        if isinstance(record, Channel) and record.metadata.get("kind") == "view":
            shot.formats[record.message_encoding] += 1
            if record.topic in wanted:
                channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            if record.publish_time != stamp_ns:
                continue
            channel = channels[record.channel_id]
            try:
                message = reader.decode(channel, state.schemas.get(channel.schema_id), record.data)
            except ViewFormatError:
                shot.errors += 1
                continue
            found[wanted[channel.topic]] = message
    camera = found.get("camera")
    if camera is None:
        shot.why_not = f"no camera view of {vehicle} at stamp {stamp_ns} in the file"
        return shot
    image = cv2.imdecode(np.frombuffer(camera.get("data", b""), np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        shot.why_not = f"the camera view at stamp {stamp_ns} is not a readable image"
        return shot
    for name in OVERLAYS:
        if name in found:
            draw_annotations(image, found[name])
            shot.overlays.append(name)
    shot.image = image
    return shot


def _bgr(color: dict[str, float] | None) -> tuple[int, int, int]:
    c = color or {}
    return tuple(int(255 * float(c.get(k, 0.0))) for k in "bgr")  # type: ignore[return-value]


def _xy(point: dict[str, float] | None) -> tuple[int, int]:
    p = point or {}
    return round(float(p.get("x", 0.0))), round(float(p.get("y", 0.0)))


def draw_annotations(image: np.ndarray, annotations: dict[str, Any]) -> None:
    """Draw a decoded ``foxglove.ImageAnnotations`` (circles, points, texts) in place."""
    for circle in annotations.get("circles", []):
        radius = round(float(circle.get("diameter", 0.0)) / 2)
        thickness = max(1, round(float(circle.get("thickness", 1.0))))
        cv2.circle(
            image, _xy(circle.get("position")), radius, _bgr(circle.get("outline_color")), thickness
        )
    for points in annotations.get("points", []):
        uv = np.array([_xy(p) for p in points.get("points", [])], dtype=np.int32)
        if not len(uv):
            continue
        color = _bgr(points.get("outline_color"))
        thickness = max(1, round(float(points.get("thickness", 1.0))))
        if points.get("type") == LINE_LOOP:
            cv2.polylines(image, [uv], True, color, thickness)
        else:
            for u, v in uv:
                cv2.circle(image, (int(u), int(v)), max(1, thickness // 2), color, -1)
    for text in annotations.get("texts", []):
        scale = float(text.get("font_size", 12.0)) / 24.0
        cv2.putText(
            image,
            str(text.get("text", "")),
            _xy(text.get("position")),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            _bgr(text.get("text_color")),
            1,
            cv2.LINE_AA,
        )
