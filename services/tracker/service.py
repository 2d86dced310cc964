"""The tracker service: latest frame in, one ``track`` per frame out, search frames while lost.

Receives ``detection`` (bounded FIFO, handled first) and ``camera/image`` latest-value
only (a slow tracker skips frames, never queues them: the skipped count is the
subscription's ``dropped`` counter), as its row of ``schemas.io`` says. Each frame
goes through ``helipad.track.Tracker.on_frame`` (paper section 4) and a ``track`` is
published for it. A found detection starts a track
through ``Tracker.on_detection``, which initialises on the frame the detection names
and re-tracks forward to the newest one (catch-up); the result is published at once.

While no pad is tracked, frames go to the detector on ``camera/search`` as JPEG,
rate-limited by message stamps to ``search_hz`` and optionally downscaled (the source
size travels in the message so the detector maps its answer back).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.pad import DEFAULT_PAD
from helipad.track import TRACKING, Tracker, TrackParams, TrackResult
from schemas import CameraImage, Detection, SearchFrame, Track
from schemas.io import service_io
from schemas.messages import corners_from_array
from services.common.node import Node
from services.common.runner import serve
from services.common.settings import ServiceSettings

SERVICE = "tracker"
_ZERO_CORNERS = np.zeros((12, 2))


@dataclass(frozen=True)
class TrackerSettings(ServiceSettings):
    """Settings of the tracker service.

    Attributes
    ----------
    pad : str
        Pad profile name or YAML file (``services.padfile.load_pad``).
    search_hz : float
        Most search frames per second of message time (0: none).
    search_scale : float
        Downscale factor of search frames (1: full size).
    jpeg_quality : int
        JPEG quality of search frames.
    buffer_frames : int
        Frames kept for catch-up (``TrackParams.buffer_frames``).
    opencv_threads : int
        OpenCV's worker threads in this process (``cv2.setNumThreads``; 0: OpenCV's
        own choice). One by default: on board the budget is CPU, and a tracking step
        split over two threads costs more CPU than on one (their hand-offs).
    """

    pad: str = DEFAULT_PAD
    search_hz: float = 5.0
    search_scale: float = 1.0
    jpeg_quality: int = 85
    buffer_frames: int = 30
    opencv_threads: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.search_hz <= 60:
            raise ValueError(f"search_hz: must be in [0, 60], got {self.search_hz}")
        if not 0.1 <= self.search_scale <= 1:
            raise ValueError(f"search_scale: must be in [0.1, 1], got {self.search_scale}")
        if not 10 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be in [10, 100], got {self.jpeg_quality}")
        if self.buffer_frames < 1:
            raise ValueError(f"buffer_frames: must be >= 1, got {self.buffer_frames}")
        if not 0 <= self.opencv_threads <= 64:
            raise ValueError(f"opencv_threads: must be in [0, 64], got {self.opencv_threads}")


@dataclass(frozen=True)
class DetectedCorners:
    """What ``Tracker.on_detection`` needs of a detection message: its (12, 2) corners."""

    corners_uv: NDArray[np.float64]


def track_message(result: TrackResult) -> Track:
    """The wire form of one tracker result (zeros where the result has no geometry)."""
    tracking = result.status == TRACKING and result.corners_uv is not None
    bbox = result.bbox_uv if tracking and result.bbox_uv is not None else np.zeros(4)
    corners = result.corners_uv if tracking and result.corners_uv is not None else _ZERO_CORNERS
    return Track(
        stamp_ns=result.stamp_ns,
        seq=result.seq,
        status=result.status if tracking or result.status != TRACKING else "lost",
        reason=result.reason[:200],
        bbox_uv=(float(bbox[0]), float(bbox[1]), float(bbox[2]), float(bbox[3])),
        corners_uv=corners_from_array(corners),
        detection_seq=-1 if result.detection_seq is None else int(result.detection_seq),
    )


def search_frame(
    image: NDArray[np.uint8], seq: int, stamp_ns: int, scale: float, quality: int
) -> SearchFrame | None:
    """``image`` as a (downscaled) JPEG search frame; None if encoding fails."""
    h, w = image.shape[:2]
    small: NDArray[np.uint8] = image
    if scale < 1:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        small = np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        return None
    sh, sw = small.shape[:2]
    return SearchFrame(stamp_ns, seq, sw, sh, w, h, "jpeg", buf.tobytes())


class TrackerService:
    """The tracker on decoded messages: ``on_detection`` and ``on_camera_image``."""

    IO = service_io(SERVICE)

    def __init__(self, node: Node, settings: TrackerSettings) -> None:
        from services.padfile import load_pad

        self.node, self.settings = node, settings
        self.tracker = Tracker(
            load_pad(settings.pad), TrackParams(buffer_frames=settings.buffer_frames)
        )
        self._pub_track = node.publisher("track", Track)
        self._pub_search = node.publisher("camera/search", SearchFrame)
        self._search_period_ns = int(1e9 / settings.search_hz) if settings.search_hz > 0 else None
        self._last_search_ns: int | None = None
        #: The status of the last track published from a frame (a loss is logged).
        self._last_status = ""

    def on_detection(self, det: Detection) -> None:
        """Start a track from a found detection (catch-up to the newest frame), publish it."""
        if not det.found:
            return
        try:
            result = self.tracker.on_detection(DetectedCorners(det.corners_array()), det.seq)
        except ValueError as exc:
            self.node.log.warning("detection on frame %d ignored: %s", det.seq, exc)
            return
        except Exception:  # a library bug costs this detection, not the service
            self.node.library_error(f"catch-up from detection on frame {det.seq}")
            self.tracker.reset()
            return
        if result is not None:
            self.node.log.info(
                "track started from detection on frame %d (newest %d): %s",
                det.seq,
                result.seq,
                result.status,
            )
            self._pub_track.put(track_message(result))

    def on_camera_image(self, frame: CameraImage) -> None:
        """Track one frame and publish its ``track``; while searching, maybe a search frame."""
        image = frame.to_array()
        try:
            result = self.tracker.on_frame(frame.seq, frame.stamp_ns, image)
        except ValueError as exc:
            self.node.log.warning("frame %d ignored: %s", frame.seq, exc)
            return
        except Exception:  # a library bug: drop the track (ibvs holds) rather than the service
            self.node.library_error(f"tracking frame {frame.seq}")
            self.tracker.reset()
            return
        message = track_message(result)
        if message.status != self._last_status:  # a loss (and its reason) is readable in the log
            if self._last_status == TRACKING:
                self.node.log.info(
                    "track %s on frame %d: %s", message.status, frame.seq, message.reason or "-"
                )
            self._last_status = message.status
        self._pub_track.put(message)
        period_ns, last_ns = self._search_period_ns, self._last_search_ns
        if result.status == TRACKING or period_ns is None:
            return
        if last_ns is not None and 0 <= frame.stamp_ns - last_ns < period_ns:
            return
        msg = search_frame(
            image, frame.seq, frame.stamp_ns, self.settings.search_scale, self.settings.jpeg_quality
        )
        if msg is not None:
            self._pub_search.put(msg)
            self._last_search_ns = frame.stamp_ns


def run(node: Node, settings: TrackerSettings) -> None:
    """The tracker process's logic: the service class under the shared runner."""
    if settings.opencv_threads > 0:  # process-wide, so here and not in the class
        cv2.setNumThreads(settings.opencv_threads)
    serve(node, TrackerService(node, settings), TrackerService.IO)
