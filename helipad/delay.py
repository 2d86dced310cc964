"""Delay compensation: bring a late feature set forward to the time of the servo step.

A frame reaches the servo ``age = now - capture`` after it was taken (encode, Wi-Fi,
decode, tracking). Over that age the drone flew the velocity commands the servo sent
before, so the features it sees are where the pad *was*. ``predict_features`` moves
them forward by integrating the interaction matrix, ``ṡ = L(s, Z) v`` with
``Ż = -v_Z``, over the camera twist the drone was commanded relative to the pad
(``CommandHistory``: what was sent, when, shifted by the command path's own delay, less
the pad's estimated velocity). The drone does not fly its command at once; this
ignores that lag (a first-order step on the commanded twist), so it over-predicts a
little while the command changes fast. Pure: time comes in as ``stamp_ns`` arguments.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.ibvs import interaction_matrix


class CommandHistory:
    """The camera twists commanded so far, each from the message time it was issued.

    A command issued at ``t`` is flown from ``t + delay`` until the next one is.
    """

    def __init__(self, horizon_s: float = 2.0) -> None:
        if not horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0, got {horizon_s!r}")
        self._horizon_ns = int(horizon_s * 1e9)
        self._items: deque[tuple[int, NDArray[np.float64]]] = deque()

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)

    def add(self, stamp_ns: int, v_camera: ArrayLike) -> None:
        """Record a command ``(vX, vY, vZ, ωZ)`` issued at ``stamp_ns`` (in order)."""
        v = np.asarray(v_camera, dtype=np.float64)
        if v.shape != (4,) or not np.all(np.isfinite(v)):
            raise ValueError(f"v_camera must be 4 finite values, got {v_camera!r}")
        t = int(stamp_ns)
        while self._items and self._items[-1][0] >= t:  # a re-issue at the same time wins
            self._items.pop()
        self._items.append((t, v.copy()))
        # Keep one command older than the horizon: it is the one flown at its start.
        while len(self._items) > 1 and self._items[1][0] < t - self._horizon_ns:
            self._items.popleft()

    def segments(
        self, start_ns: int, end_ns: int, delay_ns: int = 0
    ) -> list[tuple[float, NDArray[np.float64]]]:
        """``(duration_s, twist)`` flown over ``[start_ns, end_ns]`` (zero before any command)."""
        start_ns, end_ns = int(start_ns), int(end_ns)
        if end_ns <= start_ns:
            return []
        # Command i is flown over [t_i + delay, t_{i+1} + delay).
        edges = [(t + delay_ns, v) for t, v in self._items]
        out: list[tuple[float, NDArray[np.float64]]] = []
        current = np.zeros(4)
        t = start_ns
        for t_on, v in edges:
            if t_on <= start_ns:
                current = v
                continue
            if t_on >= end_ns:
                break
            out.append(((t_on - t) * 1e-9, current))
            t, current = t_on, v
        out.append(((end_ns - t) * 1e-9, current))
        return [(dt, v) for dt, v in out if dt > 0]


def predict_features(
    points_xy: ArrayLike,
    z_m: float,
    segments: list[tuple[float, NDArray[np.float64]]],
    *,
    max_step_s: float = 1.0 / 60.0,
) -> tuple[NDArray[np.float64], float]:
    """Features and depth after flying ``segments`` of camera twist relative to the pad.

    Parameters
    ----------
    points_xy : (N, 2) array_like
        Normalised features at the start (the frame's capture).
    z_m : float
        Depth of every point then, metres.
    segments : list of (duration_s, (4,) twist)
        Camera twist ``(vX, vY, vZ, ωZ)`` relative to the pad, piecewise constant.
    max_step_s : float
        Longest Euler step of the integration.

    Returns
    -------
    xy : (N, 2) ndarray
        The predicted features.
    z_m : float
        The predicted depth (kept above 1 cm).
    """
    xy = np.array(points_xy, dtype=np.float64)
    z = float(z_m)
    for dt_s, v in segments:
        n = max(1, int(np.ceil(dt_s / max_step_s)))
        h = dt_s / n
        for _ in range(n):
            L = interaction_matrix(xy, z)
            xy = xy + (L @ v).reshape(-1, 2) * h
            z = max(z - float(v[2]) * h, 0.01)
    return xy, z
