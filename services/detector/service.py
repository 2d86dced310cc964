"""The detector service: one ``detection`` (found or not) per search frame.

Consumes ``camera/search`` (JPEG frames the tracker sends while searching, latest value
only: the detector is the slow part, an older frame is never worth finishing) or, with
``--source image``, raw ``camera/image`` frames. Runs ``helipad.detect.detect`` with the
pad profile (paper sections 2-3) and publishes ``detection`` stamped with the frame's
``seq``/``stamp_ns``, coordinates mapped back to full-frame pixels.

A JPEG that does not decode is counted and logged, and nothing is published for it
(it is not a frame the detector saw).

With ``altitude_hint`` (off by default), the newest ``altitude`` and ``camera/info`` give the
ring's expected radius, ``fx * ring_outer_radius / z``, and the search looks in one band
around it (``radius_hint_px``, as the simulator's vision chain does): several times
cheaper than the full search. It assumes the pad lies at take-off height (the altitude is
height above take-off); it would miss a pad on a raised deck. An altitude older than
``altitude_max_age_s`` at the frame's stamp, or under 0.3 m, gives no hint. Off by
default because replay does not reproduce it: which altitude the live detector held
when a search frame came is not recorded, and the replay plan feeds the detector only
``camera/search``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.detect import Detection as PadDetection
from helipad.detect import DetectParams, detect
from helipad.pad import DEFAULT_PAD, PadSpec
from schemas import Altitude, CameraImage, CameraInfo, Detection, SearchFrame
from schemas.io import service_io
from schemas.messages import corners_from_array
from services.common.node import Node
from services.common.runner import serve
from services.common.settings import ServiceSettings

SERVICE = "detector"
SOURCES = ("search", "image")


@dataclass(frozen=True)
class DetectorSettings(ServiceSettings):
    """Settings of the detector service.

    Attributes
    ----------
    pad : str
        Pad profile name or YAML file (``services.padfile.load_pad``).
    source : str
        ``search`` (``camera/search`` JPEGs, default) or ``image`` (raw ``camera/image``).
    altitude_hint : bool
        Bound the search by the ring radius the newest altitude predicts (module docstring).
    altitude_max_age_s : float
        An altitude older than this at the frame's stamp gives no hint.
    """

    pad: str = DEFAULT_PAD
    source: str = "search"
    altitude_hint: bool = False
    altitude_max_age_s: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source not in SOURCES:
            raise ValueError(f"source: must be one of {SOURCES}, got {self.source!r}")
        if not self.altitude_max_age_s > 0:
            raise ValueError(f"altitude_max_age_s: must be > 0, got {self.altitude_max_age_s}")


MIN_HINT_ALTITUDE_M = 0.3  # below it the ring can overflow the frame: search it all


def radius_hint(
    altitude: Altitude | None,
    info: CameraInfo | None,
    pad: PadSpec,
    stamp_ns: int,
    frame_width_px: int,
    max_age_s: float,
) -> float | None:
    """The ring's expected outer radius in this frame's pixels, or None (no usable data).

    ``fx`` is the stream's (``camera/info``), rescaled to this frame's width (a search
    frame is a downscaled copy of the stream).
    """
    if altitude is None or info is None or altitude.z_m < MIN_HINT_ALTITUDE_M:
        return None
    if abs(stamp_ns - altitude.stamp_ns) > max_age_s * 1e9:
        return None
    fx = info.fx_px * frame_width_px / info.width_px
    return float(fx * pad.ring_outer_radius_m / altitude.z_m)


def decode_search_frame(msg: SearchFrame) -> NDArray[np.uint8] | None:
    """The image (grey or BGR, as sent) in a search frame, or None when the JPEG does not
    decode to its size. Colour is kept: a coloured pad's profile separates by it."""
    image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
    size = (msg.height_px, msg.width_px)
    if image is None or image.ndim not in (2, 3) or image.shape[:2] != size:
        return None
    return np.asarray(image, dtype=np.uint8)


def detection_message(
    found: PadDetection, stamp_ns: int, seq: int, scale_uv: tuple[float, float], detect_ms: float
) -> Detection:
    """The wire form of a detection, pixel coordinates multiplied by ``scale_uv``."""
    if not found:
        return Detection.not_found(stamp_ns, seq, detect_ms)
    s = np.asarray(scale_uv, dtype=np.float64)
    center = np.asarray(found.center_uv, dtype=np.float64) * s
    return Detection(
        stamp_ns=stamp_ns,
        seq=seq,
        found=True,
        center_uv=(float(center[0]), float(center[1])),
        radius_px=float(found.radius_px) * float(s.mean()),
        corners_uv=corners_from_array(np.asarray(found.corners_uv) * s),
        diag_offset=float(found.checks.get("diag_offset", 0.0)),
        centroid_offset=float(found.checks.get("centroid_offset", 0.0)),
        area_ratio=float(found.checks.get("area_ratio", 0.0)),
        half_turn=bool(found.half_turn),
        detect_ms=detect_ms,
    )


def detect_frame(
    image: NDArray[np.uint8],
    pad: PadSpec,
    params: DetectParams,
    stamp_ns: int,
    seq: int,
    scale_uv: tuple[float, float] = (1.0, 1.0),
    radius_hint_px: float | None = None,
) -> Detection:
    """Run the detector on one frame and build its message (compute time included)."""
    t0 = time.perf_counter()  # the compute time is a measurement, not a decision
    found = detect(image, pad, params, radius_hint_px=radius_hint_px)
    detect_ms = (time.perf_counter() - t0) * 1e3
    return detection_message(found, stamp_ns, seq, scale_uv, detect_ms)


class DetectorService:
    """The detector on decoded messages: one ``detection`` per search frame (or raw frame
    with ``source=image``); ``on_altitude`` and ``on_camera_info`` keep the newest of each
    for the altitude hint."""

    IO = service_io(SERVICE)

    def __init__(self, node: Node, settings: DetectorSettings) -> None:
        from services.padfile import load_pad

        self.node, self.settings = node, settings
        self.pad = load_pad(settings.pad)
        self.params = DetectParams()
        self.altitude: Altitude | None = None
        self.info: CameraInfo | None = None
        self.bad_jpeg = 0
        self._pub = node.publisher("detection", Detection)

    def inputs(self) -> tuple[str, ...]:
        """The inputs these settings use: the frame source, and the hint's two."""
        source = "camera/search" if self.settings.source == "search" else "camera/image"
        return (source, "altitude", "camera/info") if self.settings.altitude_hint else (source,)

    def on_altitude(self, altitude: Altitude) -> None:
        self.altitude = altitude

    def on_camera_info(self, info: CameraInfo) -> None:
        self.info = info

    def on_camera_search(self, msg: SearchFrame) -> None:
        """Decode the JPEG and detect; a JPEG that does not decode is counted, not answered."""
        image = decode_search_frame(msg)
        if image is None:
            self.bad_jpeg += 1
            self.node.log.warning(
                "search frame %d: JPEG does not decode to %dx%d [%d so far]",
                msg.seq,
                msg.width_px,
                msg.height_px,
                self.bad_jpeg,
            )
            return
        self._detect(image, msg.stamp_ns, msg.seq, msg.scale_to_source)

    def on_camera_image(self, frame: CameraImage) -> None:
        self._detect(frame.to_array(), frame.stamp_ns, frame.seq, (1.0, 1.0))

    def _detect(
        self, image: NDArray[np.uint8], stamp_ns: int, seq: int, scale: tuple[float, float]
    ) -> None:
        hint = None
        if self.settings.altitude_hint:
            hint = radius_hint(
                self.altitude,
                self.info,
                self.pad,
                stamp_ns,
                image.shape[1],
                self.settings.altitude_max_age_s,
            )
        try:
            out = detect_frame(
                image, self.pad, self.params, stamp_ns, seq, scale, radius_hint_px=hint
            )
        except ValueError as exc:
            self.node.log.warning("frame %d not examined: %s", seq, exc)
            return
        except Exception:  # a detector bug costs this frame, not the service
            self.node.library_error(f"detect on frame {seq}")
            return
        self._pub.put(out)
        if out.found:
            self.node.log.info("pad found on frame %d in %.1f ms", seq, out.detect_ms)


def run(node: Node, settings: DetectorSettings) -> None:
    """The detector process's logic: the service class under the shared runner."""
    serve(node, DetectorService(node, settings), DetectorService.IO)
