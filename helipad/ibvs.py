"""The modified 4-DOF image-based visual servoing law (paper section 5), one step at a time.

``IbvsController`` runs the parts of ``helipad.servo`` in order: the task gives
``e`` and ``L⁺e`` (``FeatureTask``), the controller turns them into a camera
twist (``PidController``), and the robot bounds it and changes it to the body
frame (``DroneRobot``). ``IbvsParams`` sets all three. Time comes in as
``stamp_ns`` arguments; nothing here reads a clock. How the defaults were
chosen, and what each option is worth, is in docs/servo.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.servo import (
    BEBOP2_MOUNT,
    INTERACTION_CHOICES,
    CameraMount,
    DroneRobot,
    FeatureTask,
    Gain,
    InteractionChoice,
    PidController,
    PointFeatures,
    interaction_matrix,
)

__all__ = [
    "BEBOP2_MOUNT",
    "ERROR_METRIC",
    "CameraMount",
    "Gain",
    "IbvsController",
    "IbvsOutput",
    "IbvsParams",
    "InteractionChoice",
    "PointFeatures",
    "interaction_matrix",
]

#: Name of the error metric reported with every step (paper section 6).
ERROR_METRIC = "l2_norm_normalised_xy"


@dataclass(frozen=True)
class IbvsParams:
    """Options of the servo law, each with a tested default (docs/servo.md).

    Attributes
    ----------
    gain : Gain
        λ(‖e‖). Default adaptive: λ(0) = 1.5/s, λ(∞) = 0.8/s, λ'(0) = 5, stiffer
        near the goal and gentler on a far first view.
    interaction : {"current", "desired", "mean"}
        Which ``L`` the task inverts. Default ``mean``: the current L climbs away
        on the large yaw offsets of a first view (camera retreat).
    max_velocity : tuple of 4 floats
        Body bounds on ``|vx|, |vy|`` (m/s, as a whole), ``|vz|`` (m/s) and ``|ωz|``
        (rad/s); they keep ωx = ωy = 0 (eq. 8B) nearly true.
    integral_gain : float
        ``k_i`` (1/s²) of ``-k_i ∫ L⁺e dt``: a PI law on the pose error, which
        follows a pad moving at constant velocity with no lag. 0 disables it.
    integral_axes : tuple of 4 bools
        Which camera twist components get integral action; not Z, whose
        set-point the landing logic moves.
    integral_window : float
        Integrate only while ``‖e‖·Z`` (the error at unit depth) is below this:
        no wind-up in the first, large transient.
    integral_yaw_window : float
        Integrate ωZ only while the yaw error ``|(L⁺e)_ωZ|`` (rad) is below this,
        so a first view far off in yaw does not overshoot the asked heading.
    integral_limit : tuple of 4 floats
        Bound on the integral contribution per component (anti-windup), in twist
        units: the fastest pad (0.5 m/s) plus margin, and a slow turn.
    derivative_gain : float
        ``k_d`` (s) of the damping ``-k_d d/dt(L⁺e)`` on the horizontal axes (the
        velocity relative to the pad, seen at the frame rate). 0 disables it.
    derivative_filter_s : float
        Time constant of the first-order filter on that rate.
    mount : CameraMount
        The camera extrinsic in the body frame (default ``BEBOP2_MOUNT``).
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
        if self.interaction not in INTERACTION_CHOICES:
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
        return cls(
            gain=Gain.constant(1.0), interaction="current", integral_gain=0.0, derivative_gain=0.0
        )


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
    pose_error : (4,) ndarray
        ``L⁺e``: the camera's offset from its goal (camera frame, m and rad).
    pose_error_rate : (4,) ndarray
        Its filtered rate: the camera's velocity relative to the pad.
    """

    v_camera: NDArray[np.float64]
    v_body: NDArray[np.float64]
    error: NDArray[np.float64]
    error_norm: float
    gain: float
    saturated: bool
    pose_error: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    pose_error_rate: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    metric: str = ERROR_METRIC


class IbvsController:
    """One servo step: task, then controller, then robot.

    ``v = -λ L⁺e - k_i ∫ L⁺e dt - k_d d/dt(L⁺e)``, bounded in the body frame, then
    camera -> body. ``reset()`` clears the controller's state (e.g. when the track
    is lost).
    """

    def __init__(self, params: IbvsParams | None = None) -> None:
        p = self.params = params or IbvsParams()
        self.task = FeatureTask(p.interaction)
        self.controller = PidController(
            p.gain,
            integral_gain=p.integral_gain,
            integral_axes=p.integral_axes,
            integral_window=p.integral_window,
            integral_yaw_window=p.integral_yaw_window,
            integral_limit=p.integral_limit,
            derivative_gain=p.derivative_gain,
            derivative_filter_s=p.derivative_filter_s,
        )
        self.robot = DroneRobot(p.mount, p.max_velocity)

    def reset(self) -> None:
        """Forget the integral and derivative terms and the last stamp."""
        self.controller.reset()

    @property
    def pose_error(self) -> NDArray[np.float64]:
        """The last step's pose error ``L⁺e`` (camera frame, m and rad; zeros before one)."""
        return self.controller.pose_error

    @property
    def pose_error_rate(self) -> NDArray[np.float64]:
        """Its filtered rate: the camera's velocity relative to the pad (camera frame)."""
        return self.controller.pose_error_rate

    @property
    def integral_twist(self) -> NDArray[np.float64]:
        """The integral contribution ``-k_i ∫ L⁺e dt`` (camera twist)."""
        return self.controller.integral_twist

    def step(
        self,
        points_xy: ArrayLike,
        z_m: float,
        reference_xy: ArrayLike,
        reference_z_m: float,
        stamp_ns: int,
        *,
        vz_camera: float | None = None,
        vz_body: float | None = None,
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
            Message time of the features (for the integral and damping terms).
        vz_camera, vz_body : float, optional
            Impose the camera's vZ (or the body's vertical speed, up +), e.g. by a
            descent law; only ``(vX, vY, ωZ)`` are solved, with vZ's known effect
            fed forward: ``v₃ = -L₃⁺ (λ e + L_Z vZ)``.
        """
        if vz_body is not None:
            if vz_camera is not None:
                raise ValueError("give vz_camera or vz_body, not both")
            vz_camera = self.robot.camera_vz(vz_body)
        task = self.task.compute(points_xy, z_m, reference_xy, reference_z_m, vz_camera=vz_camera)
        cmd = self.controller.step(task, stamp_ns, self.robot.saturate)
        return IbvsOutput(
            v_camera=cmd.v_camera,
            v_body=self.robot.to_body(cmd.v_camera),
            error=task.e,
            error_norm=task.error_norm,
            gain=cmd.gain,
            saturated=bool(cmd.limited.any()),
            pose_error=task.pose_error.copy(),
            pose_error_rate=self.controller.pose_error_rate,
        )
