"""The video link of a Wi-Fi drone: capture-to-availability latency, jitter, burst losses.

A frame captured at ``stamp_ns`` becomes available ``latency + jitter`` later (H.264
encode, Wi-Fi, decode), never before the frame ahead of it (the stream is in order);
its stamp stays the capture time, so whoever uses it knows its age. Losses come in
bursts (a Gilbert two-state chain: a burst starts with ``burst_start_p`` per frame and
lasts ``burst_mean_frames`` on average), as Wi-Fi drops them. The H.264 codec around the
link (``helipad.h264.VideoCodec``, on when the scenario sets a bit rate) is the
perception's: a lost frame is lost after the encoder, so its successors decode with
artefacts until the next IDR.

The same model carries the velocity commands over the Wi-Fi (a "frame" is then one
command): ``helipad.sim.scenarios.TrialSetup.command_link``, flown by the live ``sim``
backend and the fake Bebop, so video and commands share one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VideoLinkParams:
    """Latency and loss model of the video stream.

    Attributes
    ----------
    latency_s : float
        Mean capture-to-availability latency (0: a frame is available when captured).
    jitter_s : float
        Standard deviation of the latency (normal, clipped at 0).
    burst_start_p : float
        Per-frame probability that a burst of losses starts.
    burst_mean_frames : float
        Mean length of a burst, frames (geometric).
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    burst_start_p: float = 0.0
    burst_mean_frames: float = 1.0

    def __post_init__(self) -> None:
        if not (0 <= self.latency_s <= 2.0 and 0 <= self.jitter_s <= 1.0):
            raise ValueError(
                f"latency_s must be in [0, 2] and jitter_s in [0, 1], "
                f"got {self.latency_s}, {self.jitter_s}"
            )
        if not (0 <= self.burst_start_p < 1 and self.burst_mean_frames >= 1):
            raise ValueError(
                f"burst_start_p must be in [0, 1) and burst_mean_frames >= 1, "
                f"got {self.burst_start_p}, {self.burst_mean_frames}"
            )

    @property
    def ideal(self) -> bool:
        """True when every frame is available at its capture instant."""
        return self.latency_s == 0 and self.jitter_s == 0 and self.burst_start_p == 0


class VideoLink:
    """Decides, frame by frame, when (or whether) a captured frame becomes available."""

    def __init__(self, params: VideoLinkParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._in_burst = False
        self._last_ns = -1
        self.lost = 0

    def deliver(self, stamp_ns: int) -> int | None:
        """Availability time (ns) of the frame captured at ``stamp_ns``, or None if lost."""
        p = self.params
        if p.ideal:
            return int(stamp_ns)
        if self._in_burst:
            self._in_burst = self._rng.random() >= 1.0 / p.burst_mean_frames
        else:
            self._in_burst = bool(self._rng.random() < p.burst_start_p)
        if self._in_burst:
            self.lost += 1
            return None
        delay_s = max(0.0, p.latency_s + p.jitter_s * float(self._rng.normal()))
        avail_ns = max(int(stamp_ns) + round(delay_s * 1e9), self._last_ns)
        self._last_ns = avail_ns
        return avail_ns


class UndecodableFrameError(Exception):
    """A delivered frame the services never get: the decoder could make nothing of it.

    Raised by a perception with the codec on (``helipad.h264.VideoCodec``) when the stream
    has no picture yet (its first IDR, with the headers, lost): the bridge publishes only
    the frames it decodes, so to the servo this frame is lost, not a view without the pad.
    """
