"""The modified 4-DOF image-based visual servoing law (paper section 5).

ViSP-style separation:

* a *feature set* (``PointFeatures``) knows its value ``s`` and its
  interaction matrix ``L(s, Z)``;
* the *gain* (``Gain``) is a small value object, ``λ(‖e‖) = a·exp(-b‖e‖) + c``
  (constant when ``a == 0``);
* the *task* (``IbvsController``) stacks the features, picks which ``L`` to
  use (current, desired or their mean), solves ``v = -λ L⁺ e`` and hands back a
  velocity; the vehicle that flies it is someone else's business.

Frames: the servo law works in the camera optical frame (X right, Y down, Z
along the optical axis) on the twist ``(vX, vY, vZ, ωZ)``; the output is also
given in the body FLU frame through ``helipad.geometry.BODY_TO_CAMERA`` and
the camera extrinsic ``CameraMount`` (docs/architecture.md §3.4).

Time comes in as ``stamp_ns`` arguments; nothing here reads a clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.geometry import BODY_TO_CAMERA, rot_z

InteractionChoice = Literal["current", "desired", "mean"]

#: Name of the error metric reported with every step (paper section 6).
ERROR_METRIC = "l2_norm_normalised_xy"


def _as_points_xy(points_xy: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(points_xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _check_depth(z_m: float, name: str = "z_m") -> float:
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
    xy = _as_points_xy(points_xy, "points_xy")
    z = _check_depth(z_m)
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
    """Normalised image points as a visual feature set.

    Attributes
    ----------
    xy : (N, 2) ndarray
        Normalised coordinates in label order.
    """

    xy: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "xy", _as_points_xy(self.xy, "xy"))

    @property
    def s(self) -> NDArray[np.float64]:
        """The feature vector ``(2N,)``: ``x0, y0, x1, y1, ...``."""
        return self.xy.reshape(-1)

    def interaction(self, z_m: float) -> NDArray[np.float64]:
        """``L(s, Z)``, ``(2N, 4)``: see ``interaction_matrix``."""
        return interaction_matrix(self.xy, z_m)


@dataclass(frozen=True)
class Gain:
    """``λ(‖e‖) = a·exp(-b‖e‖) + c`` (ViSP's adaptive gain); constant if ``a == 0``.

    Attributes
    ----------
    a : float
        ``λ(0) - λ(∞)`` (1/s).
    b : float
        Decay rate of the adaptive part (per unit of error norm).
    c : float
        ``λ(∞)``, the gain far from the goal (1/s).
    """

    a: float = 0.0
    b: float = 0.0
    c: float = 1.0

    def __post_init__(self) -> None:
        if self.a < 0 or self.b < 0 or self.c <= 0:
            raise ValueError(f"gain needs a >= 0, b >= 0, c > 0, got {self.a}, {self.b}, {self.c}")

    @classmethod
    def constant(cls, lam: float) -> Gain:
        """A constant gain (the paper's law, with λ = 1 in its code)."""
        return cls(0.0, 0.0, lam)

    @classmethod
    def adaptive(cls, at_zero: float, at_infinity: float, slope_at_zero: float) -> Gain:
        """The adaptive gain from ``λ(0)``, ``λ(∞)`` and ``λ'(0)`` (ViSP's parametrisation)."""
        if not at_zero > at_infinity > 0 or slope_at_zero <= 0:
            raise ValueError("adaptive gain needs at_zero > at_infinity > 0 and a positive slope")
        a = at_zero - at_infinity
        return cls(a, slope_at_zero / a, at_infinity)

    def __call__(self, error_norm: float) -> float:
        return float(self.a * np.exp(-self.b * error_norm) + self.c)


@dataclass(frozen=True)
class CameraMount:
    """Camera extrinsic in the body frame.

    Attributes
    ----------
    offset_m : tuple of 3 floats
        Camera centre in body FLU coordinates, metres (``BEBOP2_MOUNT`` for
        the Bebop 2's nose camera).
    yaw_rad : float
        Rotation of the camera about the body z axis (CCW positive); 0 means
        the image top points to the nose (docs/architecture.md §3.2).
    """

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        offset = tuple(float(v) for v in self.offset_m)
        if len(offset) != 3 or not all(np.isfinite(offset)) or not np.isfinite(self.yaw_rad):
            raise ValueError(f"offset_m must be 3 finite metres and yaw_rad finite, "
                             f"got {self.offset_m!r}, {self.yaw_rad!r}")
        object.__setattr__(self, "offset_m", offset)

    @property
    def camera_to_body(self) -> NDArray[np.float64]:
        """``R_bc``: camera optical axes expressed in the body frame."""
        # BODY_TO_CAMERA is its own inverse; the mount yaw turns the camera about body z.
        return rot_z(self.yaw_rad) @ BODY_TO_CAMERA

    def twist_to_body(self, v_cam: ArrayLike) -> NDArray[np.float64]:
        """Camera twist ``(vX, vY, vZ, ωZ)`` to body ``(vx, vy, vz, ωz)`` at the body origin.

        With ωX = ωY = 0 the body angular velocity is ``R_bc ω_c`` (about z), and
        the body origin moves at ``v_cam - ω × r`` where ``r`` is the camera
        offset.
        """
        v = np.asarray(v_cam, dtype=np.float64)
        if v.shape != (4,):
            raise ValueError(f"v_cam must have shape (4,), got {v.shape}")
        R = self.camera_to_body
        lin_b = R @ v[:3]
        w_b = R @ np.array([0.0, 0.0, v[3]])
        lin_b = lin_b - np.cross(w_b, np.asarray(self.offset_m, dtype=np.float64))
        return np.array([lin_b[0], lin_b[1], lin_b[2], w_b[2]])

    def twist_to_camera(self, v_body: ArrayLike) -> NDArray[np.float64]:
        """Inverse of ``twist_to_body``."""
        v = np.asarray(v_body, dtype=np.float64)
        if v.shape != (4,):
            raise ValueError(f"v_body must have shape (4,), got {v.shape}")
        w_b = np.array([0.0, 0.0, v[3]])
        lin_cam_b = v[:3] + np.cross(w_b, np.asarray(self.offset_m, dtype=np.float64))
        R_cb = self.camera_to_body.T
        lin_c = R_cb @ lin_cam_b
        w_c = R_cb @ w_b
        return np.array([lin_c[0], lin_c[1], lin_c[2], w_c[2]])


#: The Bebop 2's camera: in the nose, 0.10 m ahead of the body centre, on its axis and at
#: its height, looking down with the image top to the nose. The figure is the
#: ``camera_offset_len`` (0.1 m, vertical 0) of the ``bebop_description`` URDF of
#: bebop_autonomy, the ROS driver for the Bebop (AutonomyLab, ``bebop_base.urdf.xacro``).
BEBOP2_MOUNT = CameraMount(offset_m=(0.10, 0.0, 0.0), yaw_rad=0.0)


@dataclass(frozen=True)
class IbvsParams:
    """Options of the servo law, each with a tested default.

    Attributes
    ----------
    gain : Gain
        Default adaptive: λ(0) = 1.5/s, λ(∞) = 0.8/s, λ'(0) = 5 (stiffer near
        the goal, gentler on a far-away first view; λ(0) is kept below the
        bandwidth of the drone's velocity loop, higher rings).
    interaction : {"current", "desired", "mean"}
        Which ``L`` the task inverts. Default ``mean``: with the large yaw
        offsets of a first view (up to ±90°) the current-L law climbs away
        (the camera-retreat effect of rotations about the optical axis); the
        mean of current and desired avoids it.
    max_velocity : tuple of 4 floats
        Bound on ``|vx|, |vy|`` (m/s), ``|vz|`` (m/s) and ``|ωz|`` (rad/s) in
        the body frame. The horizontal velocity is scaled down as a whole
        (keeping its direction); vz and the yaw rate are clipped on their own. 1 m/s needs
        ~3° of steady tilt on a Bebop, so ωx = ωy = 0 (eq. 8B) stays nearly true.
    integral_gain : float
        ``k_i`` (1/s²) of the integral term ``-k_i ∫ L⁺e dt``; ``L⁺e`` is the
        camera pose error in metres / radians, so this is a PI law on the pose
        error, which tracks a pad moving at constant velocity with zero lag.
        ``k_i ≈ λ(0)²/4`` would damp it critically near the goal; a little less
        rings less through the drone's own lag. 0 disables it.
    integral_axes : tuple of 4 bools
        Which camera twist components get integral action; not Z, whose
        set-point the landing logic moves.
    integral_window : float
        Integrate only while ``‖e‖·Z`` (the error scaled to unit depth, so it
        means the same at every altitude) is below this: no wind-up in the
        first, large transient. A pad gliding at 0.5 m/s is followed with about
        0.6 m of proportional lag while λ is still low, ``‖e‖·Z`` ≈ 2.2, inside
        the default 2.5 (at 2.0 the integral never starts and the pad, never
        caught up, leaves the view).
    integral_yaw_window : float
        Integrate ωZ only while the yaw error ``|(L⁺e)_ωZ|`` (rad) is below this: a
        first view up to 90° off would otherwise fill the yaw integral to its bound
        on the way and overshoot the asked orientation by degrees, unwinding for
        seconds (a pad that turns, a ship's deck, turns slowly: it is followed
        from inside the window).
    integral_limit : tuple of 4 floats
        Bound on the integral contribution per component (anti-windup), in the
        units of the twist: the fastest pad (0.5 m/s) plus margin, and a slow
        turn (0.1 rad/s).
    derivative_gain : float
        ``k_d`` (s) of a damping term ``-k_d d/dt(L⁺e)`` on the horizontal
        axes: the rate of the pose error is the velocity relative to the pad,
        measured by the camera at the frame rate. 0 disables it.
    derivative_filter_s : float
        Time constant of the first-order filter on that rate.
    mount : CameraMount
        The camera extrinsic in the body frame (default the Bebop 2's, ``BEBOP2_MOUNT``).
    """

    gain: Gain = field(default_factory=lambda: Gain.adaptive(1.5, 0.8, 5.0))
    interaction: InteractionChoice = "mean"
    max_velocity: tuple[float, float, float, float] = (1.0, 1.0, 0.5, 0.8)
    integral_gain: float = 0.4
    integral_axes: tuple[bool, bool, bool, bool] = (True, True, False, True)
    integral_window: float = 2.5
    integral_yaw_window: float = 0.05
    integral_limit: tuple[float, float, float, float] = (0.6, 0.6, 0.0, 0.1)
    derivative_gain: float = 0.2
    derivative_filter_s: float = 0.1
    mount: CameraMount = BEBOP2_MOUNT

    def __post_init__(self) -> None:
        if self.interaction not in ("current", "desired", "mean"):
            raise ValueError(
                f"interaction must be current, desired or mean, got {self.interaction!r}"
            )
        if len(self.max_velocity) != 4 or min(self.max_velocity) <= 0:
            raise ValueError("max_velocity must be 4 positive bounds")
        if self.integral_gain < 0 or self.integral_window <= 0 or self.integral_yaw_window <= 0:
            raise ValueError(
                "integral_gain must be >= 0, integral_window and integral_yaw_window > 0"
            )
        if self.derivative_gain < 0 or self.derivative_filter_s <= 0:
            raise ValueError("derivative_gain must be >= 0 and derivative_filter_s > 0")
        if len(self.integral_axes) != 4 or len(self.integral_limit) != 4:
            raise ValueError("integral_axes and integral_limit need 4 entries")

    @classmethod
    def paper(cls) -> IbvsParams:
        """The paper's plain law: constant λ = 1, current L, no integral or damping term."""
        return cls(gain=Gain.constant(1.0), interaction="current", integral_gain=0.0,
                   derivative_gain=0.0)


@dataclass(frozen=True)
class IbvsOutput:
    """One servo step.

    Attributes
    ----------
    v_camera : (4,) ndarray
        Camera twist ``(vX, vY, vZ, ωZ)`` in m/s and rad/s.
    v_body : (4,) ndarray
        Body FLU command ``(vx, vy, vz, ωz)``: ωz positive CCW seen from above.
    error : (2N,) ndarray
        ``e = s - s*``.
    error_norm : float
        ``‖s - s*‖`` (``ERROR_METRIC``).
    gain : float
        The λ used.
    saturated : bool
        Whether the velocity bound scaled the twist down.
    """

    v_camera: NDArray[np.float64]
    v_body: NDArray[np.float64]
    error: NDArray[np.float64]
    error_norm: float
    gain: float
    saturated: bool
    metric: str = ERROR_METRIC


class IbvsController:
    """The task: ``v = -λ L⁺e - k_i ∫ L⁺e dt - k_d d/dt(L⁺e)``, bounded, then camera -> body.

    ``e = s - s*``. The state is the integral, the filtered error rate and
    the stamp of the last step (both need the message-time step).
    ``reset()`` clears it, e.g. when the track is lost.
    """

    def __init__(self, params: IbvsParams | None = None) -> None:
        self.params = params or IbvsParams()
        self._integral = np.zeros(4)
        self._last_stamp_ns: int | None = None
        self._last_pose_err: NDArray[np.float64] | None = None
        self._rate = np.zeros(4)
        self._cap_body = np.asarray(self.params.max_velocity, dtype=np.float64)

    def reset(self) -> None:
        """Forget the integral and derivative terms and the last stamp."""
        self._integral = np.zeros(4)
        self._last_stamp_ns = None
        self._last_pose_err = None
        self._rate = np.zeros(4)

    @property
    def pose_error(self) -> NDArray[np.float64]:
        """The last step's pose error ``L⁺e`` (camera frame, m and rad; zeros before one)."""
        return np.zeros(4) if self._last_pose_err is None else self._last_pose_err.copy()

    @property
    def pose_error_rate(self) -> NDArray[np.float64]:
        """Its filtered rate: the camera's velocity relative to the pad (camera frame)."""
        return self._rate.copy()

    @property
    def integral_twist(self) -> NDArray[np.float64]:
        """The integral contribution ``-k_i ∫ L⁺e dt`` (camera twist), a velocity feed-forward."""
        return -self.params.integral_gain * self._integral

    def step(
        self,
        points_xy: ArrayLike,
        z_m: float,
        reference_xy: ArrayLike,
        reference_z_m: float,
        stamp_ns: int,
        *,
        vz_camera: float | None = None,
    ) -> IbvsOutput:
        """One servo step.

        Parameters
        ----------
        points_xy : (N, 2) array_like
            Current normalised features, label order.
        z_m : float
            Current depth of every point (altitude), metres.
        reference_xy : (N, 2) array_like
            Desired features ``s*``, same order.
        reference_z_m : float
            Depth at which ``s*`` holds (for the desired L).
        stamp_ns : int
            Message time of the features (for the integral term).
        vz_camera : float, optional
            If given, the camera's vZ is imposed (e.g. by a descent law) and only
            ``(vX, vY, ωZ)`` are solved, with its known effect fed forward:
            ``v₃ = -L₃⁺ (λ e + L_z vZ)``.
        """
        p = self.params
        s = PointFeatures(np.asarray(points_xy, dtype=np.float64))
        s_star = PointFeatures(np.asarray(reference_xy, dtype=np.float64))
        if s.xy.shape != s_star.xy.shape:
            raise ValueError(
                f"points_xy {s.xy.shape} and reference_xy {s_star.xy.shape} differ in shape"
            )
        e = s.s - s_star.s
        err = float(np.linalg.norm(e))
        lam = p.gain(err)
        L = self._interaction(s, z_m, s_star, reference_z_m)
        dt_s = self._advance(int(stamp_ns))

        if vz_camera is None:
            pose_err = np.linalg.pinv(L) @ e
            v = -lam * pose_err
        else:
            free = [0, 1, 3]
            pose_err = np.zeros(4)
            pose_err[free] = np.linalg.pinv(L[:, free]) @ e
            v = np.zeros(4)
            v[free] = -np.linalg.pinv(L[:, free]) @ (lam * e + L[:, 2] * float(vz_camera))
            v[2] = float(vz_camera)

        axes = np.asarray(p.integral_axes, dtype=bool)
        if vz_camera is not None:
            axes = axes & np.array([True, True, False, True])
        v = v + np.where(axes, self.integral_twist, 0.0)
        rate = self._pose_error_rate(pose_err, dt_s)  # also read by the landing logic
        if p.derivative_gain > 0:
            v = v - p.derivative_gain * np.where(self._DERIVATIVE_AXES, rate, 0.0)
        v, limited = self._bound(v)
        # Anti-windup: integrate only near the goal and only the components not at a bound
        # (camera X/Y are the horizontal pair, which is bounded as a whole).
        if p.integral_gain > 0 and err * float(z_m) < p.integral_window and dt_s > 0:
            grow = axes & ~limited
            grow[3] &= abs(float(pose_err[3])) < p.integral_yaw_window
            self._integral = self._integral + np.where(grow, pose_err, 0.0) * dt_s
            limit = np.asarray(p.integral_limit) / p.integral_gain
            self._integral = np.clip(self._integral, -limit, limit)
        return IbvsOutput(
            v_camera=v,
            v_body=p.mount.twist_to_body(v),
            error=e,
            error_norm=err,
            gain=lam,
            saturated=bool(limited.any()),
        )

    _DERIVATIVE_AXES = np.array([True, True, False, False])

    def _pose_error_rate(self, pose_err: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
        # d/dt L⁺e is the camera's velocity relative to the pad, seen at the frame rate:
        # a faster damping signal than the drone's own 5 Hz speed report.
        if self._last_pose_err is not None and dt_s > 0:
            raw = (pose_err - self._last_pose_err) / dt_s
            a = float(np.exp(-dt_s / self.params.derivative_filter_s))
            self._rate = a * self._rate + (1 - a) * raw
        self._last_pose_err = pose_err.copy()
        return self._rate

    def _interaction(
        self, s: PointFeatures, z_m: float, s_star: PointFeatures, z_star_m: float
    ) -> NDArray[np.float64]:
        choice = self.params.interaction
        if choice == "current":
            return s.interaction(z_m)
        if choice == "desired":
            return s_star.interaction(z_star_m)
        return 0.5 * (s.interaction(z_m) + s_star.interaction(z_star_m))

    def _advance(self, stamp_ns: int) -> float:
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if last is None or stamp_ns <= last:
            return 0.0
        # A long gap (track lost, replay jump) must not dump a large step into the integral.
        return min((stamp_ns - last) * 1e-9, 0.2)

    def _bound(self, v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Apply the bounds; also say which camera twist components were limited."""
        # The bounds are body-frame ones (they protect the small-tilt assumption). The
        # horizontal velocity is scaled as a whole (its direction kept); vz and the yaw rate
        # are clipped on their own, so a long descent or a large yaw error does not slow the
        # horizontal motion down while a moving pad is being followed.
        mount = self.params.mount
        v_b = mount.twist_to_body(v)
        cap = self._cap_body
        worst = float(np.max(np.abs(v_b[:2]) / cap[:2]))
        limited = np.array([worst > 1.0, worst > 1.0, abs(v_b[2]) > cap[2], abs(v_b[3]) > cap[3]])
        if not limited.any():
            return v, limited
        if worst > 1.0:
            v_b[:2] = v_b[:2] / worst
        v_b[2:] = np.clip(v_b[2:], -cap[2:], cap[2:])
        return mount.twist_to_camera(v_b), limited
