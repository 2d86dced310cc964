"""The servo controller: gain, integral and damping on the task's pose error ``L⁺e``.

``v = -λ(‖e‖) L⁺e - k_i ∫ L⁺e dt - k_d d/dt(L⁺e)`` (with an imposed vZ, the
proportional part also feeds forward vZ's known effect, ``-L⁺(λe + L_Z vZ)``).
The velocity bounds are the robot's (``helipad.servo.robot``); the controller is
handed its saturation so that the integral does not wind up against a bound.
Time comes in as stamps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from helipad.servo.task import TaskError

#: A velocity bound: camera twist in, the bounded twist and which components it limited out.
Saturation = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.bool_]]]

#: The damping term acts on the horizontal pair only.
_DERIVATIVE_AXES = np.array([True, True, False, False])
#: With an imposed vZ there is no vZ to integrate.
_WITHOUT_VZ = np.array([True, True, False, True])
#: A longer gap between steps (track lost, replay jump) counts as this much, in seconds.
_MAX_STEP_S = 0.2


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
class Command:
    """One controller step: the bounded camera twist and how it was made.

    Attributes
    ----------
    v_camera : (4,) ndarray
        ``(vX, vY, vZ, ωZ)``, m/s and rad/s, after the robot's bounds.
    gain : float
        The λ used.
    limited : (4,) ndarray of bool
        Which components the bounds limited.
    """

    v_camera: NDArray[np.float64]
    gain: float
    limited: NDArray[np.bool_]


class PidController:
    """PI-D on the pose error ``L⁺e``, with anti-windup.

    The state is the integral, the filtered rate of ``L⁺e`` and the stamp of the
    last step; ``reset()`` clears it (e.g. when the track is lost).

    Parameters
    ----------
    gain : Gain
        λ as a function of ``‖e‖``.
    integral_gain : float
        ``k_i`` (1/s²); 0 disables the integral.
    integral_axes : (4,) bools
        Which twist components get integral action.
    integral_window : float
        Integrate only while ``‖e‖·Z`` is below this.
    integral_yaw_window : float
        Integrate ωZ only while ``|(L⁺e)_ωZ|`` (rad) is below this.
    integral_limit : (4,) floats
        Bound on the integral's contribution per component (twist units).
    derivative_gain : float
        ``k_d`` (s) of the damping on the horizontal pair; 0 disables it.
    derivative_filter_s : float
        Time constant of the first-order filter on the rate of ``L⁺e``.
    """

    def __init__(
        self,
        gain: Gain,
        *,
        integral_gain: float,
        integral_axes: tuple[bool, bool, bool, bool],
        integral_window: float,
        integral_yaw_window: float,
        integral_limit: tuple[float, float, float, float],
        derivative_gain: float,
        derivative_filter_s: float,
    ) -> None:
        self.gain = gain
        self.integral_gain = integral_gain
        self.integral_axes = np.asarray(integral_axes, dtype=bool)
        self.integral_window = integral_window
        self.integral_yaw_window = integral_yaw_window
        self.integral_limit = np.asarray(integral_limit, dtype=np.float64)
        self.derivative_gain = derivative_gain
        self.derivative_filter_s = derivative_filter_s
        self.reset()

    def reset(self) -> None:
        """Forget the integral and derivative terms and the last stamp."""
        self._integral = np.zeros(4)
        self._last_stamp_ns: int | None = None
        self._last_pose_err: NDArray[np.float64] | None = None
        self._rate = np.zeros(4)

    @property
    def pose_error(self) -> NDArray[np.float64]:
        """The last step's ``L⁺e`` (camera frame, m and rad; zeros before one)."""
        return np.zeros(4) if self._last_pose_err is None else self._last_pose_err.copy()

    @property
    def pose_error_rate(self) -> NDArray[np.float64]:
        """Its filtered rate: the camera's velocity relative to the target (camera frame)."""
        return self._rate.copy()

    @property
    def integral_twist(self) -> NDArray[np.float64]:
        """The integral contribution ``-k_i ∫ L⁺e dt`` (camera twist)."""
        return -self.integral_gain * self._integral

    def step(self, task: TaskError, stamp_ns: int, saturate: Saturation) -> Command:
        """One control step on ``task`` at message time ``stamp_ns``, bounded by ``saturate``."""
        lam = self.gain(task.error_norm)
        dt_s = self._advance(int(stamp_ns))
        pose_err = task.pose_error
        if task.imposed_vz is None or task.known_rate is None:
            v = -lam * pose_err
        else:
            v = -task.solve(lam * task.e + task.known_rate)
            v[2] = task.imposed_vz
        axes = self.integral_axes if task.imposed_vz is None else self.integral_axes & _WITHOUT_VZ
        v = v + np.where(axes, self.integral_twist, 0.0)
        rate = self._update_rate(pose_err, dt_s)
        if self.derivative_gain > 0:
            v = v - self.derivative_gain * np.where(_DERIVATIVE_AXES, rate, 0.0)
        v, limited = saturate(v)
        self._wind(task, pose_err, axes & ~limited, dt_s)
        return Command(v_camera=v, gain=lam, limited=limited)

    def _wind(
        self, task: TaskError, pose_err: NDArray[np.float64], grow: NDArray[np.bool_], dt_s: float
    ) -> None:
        # Anti-windup: integrate only near the goal (‖e‖·Z, the error at unit depth) and only
        # the components the bounds left alone; the yaw only once its error is small.
        k_i = self.integral_gain
        if not (k_i > 0 and task.error_norm * task.z_m < self.integral_window and dt_s > 0):
            return
        grow = grow.copy()
        grow[3] &= abs(float(pose_err[3])) < self.integral_yaw_window
        self._integral = self._integral + np.where(grow, pose_err, 0.0) * dt_s
        limit = self.integral_limit / k_i
        self._integral = np.clip(self._integral, -limit, limit)

    def _update_rate(self, pose_err: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
        # d/dt L⁺e is the camera's velocity relative to the pad, seen at the frame rate:
        # a faster damping signal than the drone's own 5 Hz speed report.
        if self._last_pose_err is not None and dt_s > 0:
            raw = (pose_err - self._last_pose_err) / dt_s
            a = float(np.exp(-dt_s / self.derivative_filter_s))
            self._rate = a * self._rate + (1 - a) * raw
        self._last_pose_err = pose_err.copy()
        return self._rate

    def _advance(self, stamp_ns: int) -> float:
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if last is None or stamp_ns <= last:
            return 0.0
        return min((stamp_ns - last) * 1e-9, _MAX_STEP_S)
