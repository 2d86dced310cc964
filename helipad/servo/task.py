"""The servo task: stack the features, choose ``L``, and give ``e``, ``L`` and ``L⁺e``.

ViSP's split: the task knows the features and which interaction matrix to invert
(current, desired, or their mean); the gain and the control terms are the
controller's (``helipad.servo.controller``). ``L⁺`` is computed once per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.servo.features import PointFeatures

InteractionChoice = Literal["current", "desired", "mean"]
INTERACTION_CHOICES: tuple[InteractionChoice, ...] = ("current", "desired", "mean")

#: Index of the camera vZ in the twist ``(vX, vY, vZ, ωZ)``, and the others.
_VZ = 2
_WITHOUT_VZ = (0, 1, 3)


def _embed(values: NDArray[np.float64], solved: tuple[int, ...]) -> NDArray[np.float64]:
    if len(solved) == 4:
        return values
    out = np.zeros(4)
    out[list(solved)] = values
    return out


@dataclass(frozen=True)
class TaskError:
    """One evaluation of the task.

    Attributes
    ----------
    e : (2N,) ndarray
        ``s - s*``.
    error_norm : float
        ``‖e‖``.
    L : (2N, 4) ndarray
        The interaction matrix chosen.
    pinv : (k, 2N) ndarray
        ``L⁺`` over the ``k`` solved twist components (``solved``).
    solved : tuple of int
        Which twist components ``(vX, vY, vZ, ωZ)`` are solved: all four, or all
        but an imposed vZ.
    pose_error : (4,) ndarray
        ``L⁺e``: the camera's pose error (m, m, m, rad), zero on an imposed vZ.
    z_m : float
        The current depth ``L`` was built with.
    imposed_vz : float or None
        The camera vZ fixed from outside (a descent law), if any.
    known_rate : (2N,) ndarray or None
        ``L_Z vZ``, the feature motion that imposed vZ causes (to feed forward).
    """

    e: NDArray[np.float64]
    error_norm: float
    L: NDArray[np.float64]
    pinv: NDArray[np.float64]
    solved: tuple[int, ...]
    pose_error: NDArray[np.float64]
    z_m: float
    imposed_vz: float | None = None
    known_rate: NDArray[np.float64] | None = None

    def solve(self, rate: NDArray[np.float64]) -> NDArray[np.float64]:
        """``L⁺ rate``: the twist ``(4,)`` that best produces a feature rate ``(2N,)``.

        Components that are not solved (an imposed vZ) are zero.
        """
        return _embed(self.pinv @ rate, self.solved)


class FeatureTask:
    """``e = s - s*`` over the stacked point features, and the ``L`` it is inverted with.

    Parameters
    ----------
    interaction : {"current", "desired", "mean"}
        ``L(s, Z)``, ``L(s*, Z*)``, or their mean.
    """

    def __init__(self, interaction: InteractionChoice = "mean") -> None:
        if interaction not in INTERACTION_CHOICES:
            raise ValueError(f"interaction must be current, desired or mean, got {interaction!r}")
        self.interaction = interaction

    def compute(
        self,
        points_xy: ArrayLike,
        z_m: float,
        reference_xy: ArrayLike,
        reference_z_m: float,
        *,
        vz_camera: float | None = None,
    ) -> TaskError:
        """Evaluate the task at the current features ``points_xy`` (depth ``z_m``).

        ``reference_xy`` is ``s*``, holding at depth ``reference_z_m``. With
        ``vz_camera`` the camera's vZ is imposed: ``L⁺`` covers ``(vX, vY, ωZ)`` only
        and ``known_rate`` carries vZ's effect on the features.
        """
        s = PointFeatures(np.asarray(points_xy, dtype=np.float64))
        s_star = PointFeatures(np.asarray(reference_xy, dtype=np.float64))
        if s.xy.shape != s_star.xy.shape:
            raise ValueError(
                f"points_xy {s.xy.shape} and reference_xy {s_star.xy.shape} differ in shape"
            )
        e = s.s - s_star.s
        L = self._interaction(s, z_m, s_star, reference_z_m)
        known_rate = None
        if vz_camera is None:
            solved: tuple[int, ...] = (0, 1, 2, 3)
            pinv = np.asarray(np.linalg.pinv(L), dtype=np.float64)
        else:
            solved = _WITHOUT_VZ
            pinv = np.asarray(np.linalg.pinv(L[:, list(solved)]), dtype=np.float64)
            known_rate = L[:, _VZ] * float(vz_camera)
        pose_error = _embed(pinv @ e, solved)
        return TaskError(
            e=e,
            error_norm=float(np.linalg.norm(e)),
            L=L,
            pinv=pinv,
            solved=solved,
            pose_error=pose_error,
            z_m=float(z_m),
            imposed_vz=None if vz_camera is None else float(vz_camera),
            known_rate=known_rate,
        )

    def _interaction(
        self, s: PointFeatures, z_m: float, s_star: PointFeatures, z_star_m: float
    ) -> NDArray[np.float64]:
        if self.interaction == "current":
            return s.interaction(z_m)
        if self.interaction == "desired":
            return s_star.interaction(z_star_m)
        return 0.5 * (s.interaction(z_m) + s_star.interaction(z_star_m))
