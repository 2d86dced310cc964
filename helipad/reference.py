"""Reference features ``s*`` for the servo law (paper sections 5 and 6).

Two ways to get one:

* ``reference_from_pose``: project the pad profile's 12 corners (label order,
  ``PadSpec.corners_m``) from a desired pose, the camera at a height above the
  pad centre with a yaw relative to the pad;
* ``reference_from_features``: save the features seen at the final pose, as the
  paper does ("the reference image features based on the final position of
  the quad-rotor just above helipad was saved"), ``helipad teach``.

The H is symmetric under a half turn, so an asked orientation is honoured up
to 180°: ``Reference.nearest`` picks, of ``s*`` and its half-turn relabelling,
the one the current view is less rotated from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import CameraIntrinsics
from helipad.geometry import CameraPose, PadPose, project_pad_points, rot_z
from helipad.pad import PadSpec

if TYPE_CHECKING:
    from helipad.ibvs import CameraMount


def half_turn_permutation(corners_m: ArrayLike) -> NDArray[np.int64]:
    """Permutation ``perm`` with ``corners[perm[i]] == -corners[i]`` (the H's half turn).

    Parameters
    ----------
    corners_m : (N, 2) array_like
        Pad-frame corners centred on the pad, label order.
    """
    c = np.asarray(corners_m, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"corners_m must have shape (N, 2), got {c.shape}")
    d = np.linalg.norm(-c[:, None, :] - c[None, :, :], axis=2)
    perm = np.argmin(d, axis=1)
    scale = float(np.max(np.linalg.norm(c, axis=1)))
    if sorted(perm.tolist()) != list(range(len(c))) or np.max(d[np.arange(len(c)), perm]) > (
        1e-6 * scale
    ):
        raise ValueError("corners_m is not symmetric under a half turn about its centre")
    return perm.astype(np.int64)


def rotation_between(from_xy: ArrayLike, to_xy: ArrayLike) -> float:
    """In-plane angle (rad) of the best rotation taking ``from_xy`` onto ``to_xy``.

    Both are ``(N, 2)`` in the same label order; centroids and scale are
    removed first (a least-squares Procrustes angle). Positive is clockwise on
    screen (x right, y down).
    """
    a = np.asarray(from_xy, dtype=np.float64)
    b = np.asarray(to_xy, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"from_xy {a.shape} and to_xy {b.shape} must both be (N, 2)")
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a * b))
    return float(np.arctan2(cross, dot))


@dataclass(frozen=True)
class Reference:
    """Desired features and the depth they hold at.

    Attributes
    ----------
    xy : (N, 2) ndarray
        ``s*``, normalised coordinates in label order.
    z_m : float
        Depth (altitude) of the pad when the view is ``xy``.
    half_turn : (N,) ndarray of int
        The H's half-turn relabelling of the label order.
    source : str
        ``"pose"`` or ``"taught"``.
    """

    xy: NDArray[np.float64]
    z_m: float
    half_turn: NDArray[np.int64]
    source: str = "pose"

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or not np.all(np.isfinite(xy)):
            raise ValueError(f"xy must be a finite (N, 2) array, got shape {xy.shape}")
        perm = np.asarray(self.half_turn, dtype=np.int64)
        if perm.shape != (len(xy),) or sorted(perm.tolist()) != list(range(len(xy))):
            raise ValueError("half_turn must be a permutation of the point indices")
        if not (np.isfinite(self.z_m) and self.z_m > 0):
            raise ValueError(f"z_m must be a positive depth, got {self.z_m!r}")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "half_turn", perm)

    def flipped(self) -> Reference:
        """The same view with the half-turn relabelling applied (the other symmetric s*)."""
        return Reference(self.xy[self.half_turn], self.z_m, self.half_turn, self.source)

    def nearest(self, points_xy: ArrayLike) -> Reference:
        """Of ``self`` and ``self.flipped()``, the one ``points_xy`` is less rotated from."""
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.shape != self.xy.shape:
            raise ValueError(f"points_xy must have shape {self.xy.shape}, got {pts.shape}")
        flipped = self.flipped()
        if abs(rotation_between(pts, flipped.xy)) < abs(rotation_between(pts, self.xy)):
            return flipped
        return self

    def at_depth(self, z_m: float) -> NDArray[np.float64]:
        """``s*`` seen from ``z_m`` instead of ``self.z_m`` on the same vertical line.

        For a nadir camera moving straight down every normalised coordinate
        scales as ``x = X/Z``, so this is exact (used by the final descent).
        """
        if not (np.isfinite(z_m) and z_m > 0):
            raise ValueError(f"z_m must be a positive depth, got {z_m!r}")
        return self.xy * (self.z_m / float(z_m))

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (written to YAML by ``helipad teach``)."""
        return {
            "source": self.source,
            "z_m": float(self.z_m),
            "xy": self.xy.tolist(),
            "half_turn": self.half_turn.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Reference:
        """Build from ``to_dict`` output, with errors naming the bad key."""
        if not isinstance(data, dict):
            raise ValueError(f"reference must be a mapping, got {type(data).__name__}")
        missing = {"z_m", "xy", "half_turn"} - set(data)
        if missing:
            raise ValueError(f"reference is missing {', '.join(sorted(missing))}")
        try:
            xy = np.asarray(data["xy"], dtype=np.float64)
            perm = np.asarray(data["half_turn"], dtype=np.int64)
            z = float(data["z_m"])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bad reference: {exc}") from None
        return cls(xy, z, perm, str(data.get("source", "taught")))


def reference_from_pose(
    pad: PadSpec,
    camera: CameraIntrinsics,
    z_m: float,
    yaw_rad: float = 0.0,
    *,
    mount: CameraMount | None = None,
) -> Reference:
    """``s*`` for the drone ``z_m`` above the pad centre, yawed ``yaw_rad`` from the pad.

    Without ``mount`` the camera is taken to be at the drone's centre. With one, ``s*`` is
    what the camera sees from where the mount puts it when the drone's *centre* is over
    the pad: servoing to it lands the centre, not the camera, on the pad.

    Parameters
    ----------
    pad : PadSpec
        The pad profile; its ``corners_m()`` give the label order.
    camera : CameraIntrinsics
        Intrinsics used to normalise (only the projection matters: the result
        is in normalised coordinates).
    z_m : float
        Camera height above the pad, metres.
    yaw_rad : float
        Drone yaw minus pad yaw (CCW positive); 0 shows the H upright.
    mount : CameraMount, optional
        The camera's place on the drone (``helipad.ibvs.CameraMount``).
    """
    if not (np.isfinite(z_m) and z_m > 0):
        raise ValueError(f"z_m must be a positive height, got {z_m!r}")
    corners = pad.corners_m()
    cam = np.array([0.0, 0.0, float(z_m)])
    cam_yaw = float(yaw_rad)
    if mount is not None:
        cam = cam + rot_z(float(yaw_rad)) @ np.asarray(mount.offset_m, dtype=np.float64)
        cam_yaw += mount.yaw_rad
        if not cam[2] > 0:
            raise ValueError(f"the camera must be above the pad, got height {cam[2]!r}")
    pose = CameraPose(float(cam[0]), float(cam[1]), float(cam[2]), cam_yaw)
    uv = project_pad_points(camera, pose, PadPose(), corners)
    return Reference(camera.normalise(uv), float(cam[2]), half_turn_permutation(corners), "pose")


def estimate_depth(points_xy: ArrayLike, pad: PadSpec) -> float:
    """Depth of a nadir view from the spread of its features against the pad's metric corners."""
    xy = np.asarray(points_xy, dtype=np.float64)
    corners = pad.corners_m()
    if xy.shape != corners.shape:
        raise ValueError(f"points_xy must have shape {corners.shape}, got {xy.shape}")
    spread_xy = float(np.sum((xy - xy.mean(axis=0)) ** 2))
    if spread_xy <= 0:
        raise ValueError("points_xy are all at one point")
    return float(np.sqrt(np.sum(corners**2) / spread_xy))


def reference_from_features(
    points_xy: ArrayLike, pad: PadSpec, z_m: float | None = None
) -> Reference:
    """Teach: the current features (label order) become ``s*``.

    ``z_m`` is the altitude at teaching time; if omitted it is estimated from
    the pad's known size (``estimate_depth``).
    """
    xy = np.asarray(points_xy, dtype=np.float64)
    corners = pad.corners_m()
    if xy.shape != corners.shape:
        raise ValueError(f"points_xy must have shape {corners.shape}, got {xy.shape}")
    depth = estimate_depth(xy, pad) if z_m is None else float(z_m)
    return Reference(xy, depth, half_turn_permutation(corners), "taught")
