"""H.264 as the Bebop 2 streams it: the drone's encoder, the computer's decoder, the link between.

``H264Encoder`` is libx264 at the Bebop's stream settings (ultrafast, zerolatency, an IDR
every second, its 2.5 Mbit/s cap); ``H264Decoder`` is PyAV's h264 decoder set up for
latency. The bridge decodes the real drone's stream with the decoder, the fake Bebop and
the benchmark encode with the encoder, and the simulator runs its rendered frames through
both (``VideoCodec``), so the tracker sees codec artefacts wherever it runs.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import time
from fractions import Fraction

import av
import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

#: The Bebop 2's stream bit rate cap, bits/s (``arstream2_max_bitrate`` of its handshake).
BEBOP_MAX_BITRATE_BPS = 2_500_000
#: Its frame rate and its IDR period (frames).
BEBOP_FPS = 30
BEBOP_KEYINT = 30
#: Codec timings kept by ``VideoCodec`` (the last 10 s at 30 fps).
TIMING_SAMPLES = 300


class H264Encoder:
    """libx264 for a live stream: ultrafast, zerolatency (no B-frames, no lookahead).

    SPS/PPS are repeated on every IDR (one per ``keyint`` frames), so a
    receiver that joins late starts within a second. ``max_bitrate_bps`` caps the
    stream as the drone caps its own (VBV, one second of buffer); 0 leaves libx264's
    constant quality alone. ``threads`` 0 lets libx264 choose (one slice per thread, so
    the bitstream depends on the machine's cores); 1 gives the same bits everywhere.
    """

    def __init__(
        self,
        width_px: int = 856,
        height_px: int = 480,
        fps: int = BEBOP_FPS,
        keyint: int = BEBOP_KEYINT,
        max_bitrate_bps: int = BEBOP_MAX_BITRATE_BPS,
        threads: int = 0,
    ):
        if max_bitrate_bps < 0:
            raise ValueError(f"max_bitrate_bps must be >= 0, got {max_bitrate_bps}")
        if width_px < 2 or height_px < 2 or width_px % 2 or height_px % 2:
            raise ValueError(f"frame size must be even and >= 2, got {width_px}x{height_px}")
        if not 1 <= fps <= 120 or keyint < 1 or threads < 0:
            raise ValueError(
                f"fps must be in [1, 120], keyint >= 1, threads >= 0; "
                f"got {fps}, {keyint}, {threads}"
            )
        self.width_px, self.height_px = width_px, height_px
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = width_px, height_px
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = Fraction(1, fps)
        ctx.framerate = Fraction(fps, 1)
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "x264-params": f"repeat-headers=1:keyint={keyint}:min-keyint={keyint}"
            + (
                f":vbv-maxrate={kbps}:vbv-bufsize={kbps}"
                if (kbps := max_bitrate_bps // 1000)
                else ""
            )
            + (f":threads={threads}" if threads else ""),
        }
        self._ctx = ctx
        self._pts = 0

    def encode(self, image: NDArray[np.uint8]) -> bytes:
        """One frame (H, W) gray or (H, W, 3) BGR uint8 -> its Annex-B access unit."""
        if (
            image.dtype != np.uint8
            or image.shape[:2] != (self.height_px, self.width_px)
            or image.ndim not in (2, 3)
            or (image.ndim == 3 and image.shape[2] != 3)
        ):
            raise ValueError(
                f"image must be uint8 {self.height_px}x{self.width_px} (gray or BGR), "
                f"got {image.dtype} {image.shape}"
            )
        fmt = "gray" if image.ndim == 2 else "bgr24"
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format=fmt)
        frame = frame.reformat(format="yuv420p")
        frame.pts = self._pts
        self._pts += 1
        return b"".join(bytes(p) for p in self._ctx.encode(frame))


class H264Decoder:
    """PyAV's h264 decoder set up for latency: no frame threads, low-delay flag.

    The bridge's frames are what this decoder makes of the access units it publishes on
    ``camera/video``; replay decodes a recording's units with it again, so the same
    settings (``color``) give the same pixels. A unit whose reference was lost decodes
    all the same (FFmpeg conceals what it cannot predict): the artefacts last until the
    next IDR, as behind a real drone.
    """

    LOW_DELAY_FLAG = 1 << 19  # AV_CODEC_FLAG_LOW_DELAY

    def __init__(self, color: bool = False) -> None:
        ctx = av.CodecContext.create("h264", "r")
        ctx.thread_type = "SLICE"
        with contextlib.suppress(AttributeError, TypeError, ValueError):
            ctx.flags = int(ctx.flags) | self.LOW_DELAY_FLAG
        self._ctx = ctx
        self._fmt = "bgr24" if color else "gray"
        self.errors = 0

    def decode(self, annexb: bytes) -> list[NDArray[np.uint8]]:
        """Decode one access unit; a corrupt unit yields [] and counts an error."""
        try:
            frames = self._ctx.decode(av.Packet(annexb))
        except (av.FFmpegError, ValueError) as exc:
            self.errors += 1
            log.debug("h264 decode error: %s", exc)
            return []
        return [np.asarray(f.to_ndarray(format=self._fmt), dtype=np.uint8) for f in frames]


class VideoCodec:
    """The drone's encoder and the computer's decoder, with the Wi-Fi hop between them.

    Every captured frame is encoded (``send``), lost or not; a frame the link loses is
    lost after the encoder, as over Wi-Fi, so the decoder predicts the P-frames that
    follow from a picture they were not coded against and their artefacts last until the
    next IDR (one per ``keyint`` frames). A frame the decoder cannot make anything of
    (its IDR, with the stream's headers, lost) is not available, as the bridge publishes
    only the frames it decodes. One encoder thread, so a trial's pixels do not depend on
    the machine's cores. ``encode_ms`` / ``decode_ms``: wall milliseconds of the last frames.
    """

    def __init__(
        self,
        width_px: int,
        height_px: int,
        *,
        fps: int = BEBOP_FPS,
        keyint: int = BEBOP_KEYINT,
        max_bitrate_bps: int = BEBOP_MAX_BITRATE_BPS,
        color: bool = False,
    ) -> None:
        self.encoder = H264Encoder(width_px, height_px, fps, keyint, max_bitrate_bps, threads=1)
        self.decoder = H264Decoder(color=color)
        self.color = color
        self.frames_lost = 0
        self.frames_undecodable = 0
        self.encode_ms: collections.deque[float] = collections.deque(maxlen=TIMING_SAMPLES)
        self.decode_ms: collections.deque[float] = collections.deque(maxlen=TIMING_SAMPLES)

    def send(self, image: NDArray[np.uint8], delivered: bool) -> NDArray[np.uint8] | None:
        """Encode ``image``; the decoded picture if the link ``delivered`` it, else None."""
        if (image.ndim == 3) != self.color:
            raise ValueError(
                f"image must be {'BGR' if self.color else 'gray'} for this codec, "
                f"got shape {image.shape}"
            )
        t0 = time.perf_counter()
        unit = self.encoder.encode(image)
        t1 = time.perf_counter()
        self.encode_ms.append((t1 - t0) * 1e3)
        if not delivered:
            self.frames_lost += 1
            return None
        frames = self.decoder.decode(unit) if unit else []
        self.decode_ms.append((time.perf_counter() - t1) * 1e3)
        if not frames:
            self.frames_undecodable += 1
            return None
        return frames[-1]
