"""Point features: a value ``s`` and its interaction matrix ``L(s, Z)`` (paper section 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def as_points_xy(points_xy: ArrayLike, name: str) -> NDArray[np.float64]:
    """``points_xy`` as a finite ``(N, 2)`` float64 array, or a ``ValueError`` naming it."""
    arr = np.asarray(points_xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def check_depth(z_m: float, name: str = "z_m") -> float:
    """``z_m`` as a float, or a ``ValueError`` if it is not a positive finite depth."""
    z = float(z_m)
    if not np.isfinite(z) or z <= 0:
        raise ValueError(f"{name} must be a positive finite depth in metres, got {z_m!r}")
    return z


def interaction_matrix(points_xy: ArrayLike, z_m: float) -> NDArray[np.float64]:
    """The reduced point interaction matrix, eq. (11B), stacked for N points.

    Parameters
    ----------
    points_xy : (N, 2) array_like
        Normalised image coordinates of the points.
    z_m : float
        Depth of every point (the altitude, paper section 5).

    Returns
    -------
    (2N, 4) ndarray
        Rows ``[-1/Z, 0, x/Z, y]`` and ``[0, -1/Z, y/Z, -x]`` per point, acting
        on the camera twist ``(vX, vY, vZ, ωZ)`` (ωX = ωY = 0, eq. 8B).
    """
    xy = as_points_xy(points_xy, "points_xy")
    z = check_depth(z_m)
    x, y = xy[:, 0], xy[:, 1]
    L = np.zeros((2 * len(xy), 4))
    L[0::2, 0] = -1.0 / z
    L[0::2, 2] = x / z
    L[0::2, 3] = y
    L[1::2, 1] = -1.0 / z
    L[1::2, 2] = y / z
    L[1::2, 3] = -x
    return L


@dataclass(frozen=True)
class PointFeatures:
    """Normalised image points (the 12 H corners, label order) as one stacked feature.

    Attributes
    ----------
    xy : (N, 2) ndarray
        Normalised coordinates in label order.
    """

    xy: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "xy", as_points_xy(self.xy, "xy"))

    @property
    def s(self) -> NDArray[np.float64]:
        """The feature vector ``(2N,)``: ``x0, y0, x1, y1, ...``."""
        return self.xy.reshape(-1)

    def interaction(self, z_m: float) -> NDArray[np.float64]:
        """``L(s, Z)``, ``(2N, 4)``: see ``interaction_matrix``."""
        return interaction_matrix(self.xy, z_m)
