"""The real vision chain in the loop: renderer -> detector (until found) -> tracker.

Each camera instant is rendered by ``helipad.render`` (856x480 for the Bebop
2) on the trial's textured, cluttered ground. While the tracker has no track,
every ``detect_every``-th frame goes to ``helipad.detect.detect`` (the rate
limit of ``camera/search``) and its answer reaches the tracker
``detect_latency_frames`` later, as over the link, so the tracker's catch-up
runs as in the system. The 12 corners of a tracking result are what the IBVS
sees; nothing here looks at the ground truth except the renderer.

With a codec (``helipad.h264.VideoCodec``, the scenario's ``video_bitrate_kbps``) every
rendered frame is H.264 encoded, the frames the link delivers are decoded, and the
detector and the tracker see the decoded picture; a frame the link loses is still
rendered and encoded (``lose``), as the drone's encoder never knows, so the frames after
it decode against a missing reference.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from helipad.camera import CameraIntrinsics
from helipad.detect import Detection, DetectParams, detect
from helipad.pad import PadSpec
from helipad.render import Background, RenderConditions, make_background, render_view
from helipad.sim.scenarios import TrialSetup
from helipad.sim.video import UndecodableFrameError
from helipad.sim.world import Truth
from helipad.track import Tracker, TrackParams

if TYPE_CHECKING:
    from helipad.h264 import VideoCodec


class VisionPerception:
    """Renderer + detector + tracker, as the services would run them."""

    name = "vision"

    def __init__(
        self,
        pad: PadSpec,
        camera: CameraIntrinsics,
        conditions: RenderConditions,
        background: Background | None,
        rng: np.random.Generator,
        *,
        detect_every: int = 3,
        detect_latency_frames: int = 3,
        detect_params: DetectParams | None = None,
        track_params: TrackParams | None = None,
        codec: VideoCodec | None = None,
    ) -> None:
        if detect_every < 1 or detect_latency_frames < 0:
            raise ValueError("detect_every must be >= 1 and detect_latency_frames >= 0")
        self.pad, self.camera = pad, camera
        self.conditions, self.background = conditions, background
        self._rng = rng
        self.detect_every = detect_every
        self.detect_latency_frames = detect_latency_frames
        self.detect_params = detect_params or DetectParams()
        self.tracker = Tracker(pad, track_params or TrackParams())
        self._inflight: deque[tuple[int, int, Detection]] = deque()  # (due seq, frame seq, det)
        self.codec = codec
        self.last_image: NDArray[np.uint8] | None = None
        self.detections_run = 0

    def observe(
        self, seq: int, stamp_ns: int, truth: Truth, altitude_m: float | None = None
    ) -> NDArray[np.float64] | None:
        """Render frame ``seq`` and return the tracked corners (pixels) or ``None``.

        Raises ``UndecodableFrameError`` when the codec could not decode the frame.
        """
        if truth.camera.z_m <= 0.05:
            return None
        image = self._render(truth)
        if self.codec is not None:
            decoded = self.codec.send(image, delivered=True)
            if decoded is None:
                raise UndecodableFrameError(f"frame {seq}: the decoder has no picture yet")
            image = decoded
        self.last_image = image
        result = self.tracker.on_frame(seq, stamp_ns, image)
        while self._inflight and self._inflight[0][0] <= seq:
            _, frame_seq, det = self._inflight.popleft()
            if not result:
                started = self.tracker.on_detection(det, frame_seq)
                if started is not None:
                    result = started
        if not result and not self._inflight and seq % self.detect_every == 0:
            hint = None
            if altitude_m is not None and altitude_m > 0.3:
                # The ring's expected radius from the altitude (bounds the Hough search).
                hint = self.camera.fx_px * self.pad.ring_outer_radius_m / altitude_m
            det = detect(image, self.pad, self.detect_params, radius_hint_px=hint)
            self.detections_run += 1
            if det:
                self._inflight.append((seq + self.detect_latency_frames, seq, det))
        return result.corners_uv if result else None

    def lose(self, seq: int, stamp_ns: int, truth: Truth) -> None:
        """Frame ``seq`` is captured (and encoded) but lost on the link: nobody sees it."""
        if self.codec is not None and truth.camera.z_m > 0.05:
            self.codec.send(self._render(truth), delivered=False)

    def _render(self, truth: Truth) -> NDArray[np.uint8]:
        view = render_view(
            self.pad,
            self.camera,
            truth.camera,
            truth.pad,
            self._rng,
            self.conditions,
            background=self.background,
        )
        return view.image


def vision_factory(setup: TrialSetup, pad: PadSpec, camera: CameraIntrinsics) -> VisionPerception:
    """The vision chain for a trial: its ground, its light, its frame noise, its codec."""
    bg_rng = np.random.default_rng(setup.background_seed)
    start = setup.pad.start
    background = make_background(
        camera, bg_rng, clutter=True, keep_clear=((start.x_m, start.y_m, 0.8),)
    )
    codec = None
    if setup.video_bitrate_kbps:
        from helipad.h264 import VideoCodec  # PyAV, loaded only when a trial codes its video

        codec = VideoCodec(
            camera.width_px, camera.height_px, max_bitrate_bps=setup.video_bitrate_kbps * 1000
        )
    return VisionPerception(
        pad,
        camera,
        setup.conditions,
        background,
        np.random.default_rng(setup.frame_seed),
        codec=codec,
    )
