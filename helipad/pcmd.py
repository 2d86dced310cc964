"""Body-frame velocity command -> Bebop PCMD (docs/architecture.md §5.1).

PCMD: ``roll, pitch, yaw, gaz`` integer percentages in [-100, 100] of the
drone's max tilt, max yaw rate and max vertical speed settings; ``flag`` 1
uses roll/pitch, 0 hovers (the autopilot brakes and holds). Pitch + = nose
down = forward; roll + = right; yaw + = clockwise; gaz + = up.

The command is body FLU: ``vx`` forward, ``vy`` left, ``vz`` up, ``ωz`` CCW
seen from above. So ``vy > 0`` needs roll < 0 and ``ωz > 0`` needs yaw < 0.

Mapping (the same code drives the simulator and the real bridge):

* ``gaz`` and ``yaw`` are rate set-points on the Bebop: a straight scaling.
* ``roll``/``pitch`` set a tilt, i.e. an acceleration ``g·tan(tilt)`` against
  linear drag ``k·v``. A calibrated feed-forward tilt ``atan(k·v_cmd / g)``
  holds ``v_cmd`` in still air; when a measured speed is given (the Bebop's
  ``SpeedChanged``, ~5 Hz) a velocity loop adds ``k_v·(v_cmd - v_meas)``,
  which speeds up the response, and ``VelocityLoop`` also integrates the
  speed error, which removes the steady offset a wind leaves (drag on the air
  speed, not the ground speed, so a P loop alone holds ``k·w/(k + k_v)`` of
  error in a wind ``w``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Pcmd:
    """One piloting command, as sent to the drone at 20 Hz."""

    flag: int
    roll: int
    pitch: int
    yaw: int
    gaz: int

    def __post_init__(self) -> None:
        if self.flag not in (0, 1):
            raise ValueError(f"flag must be 0 or 1, got {self.flag!r}")
        for name in ("roll", "pitch", "yaw", "gaz"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or not -100 <= value <= 100:
                raise ValueError(f"{name} must be an integer in [-100, 100], got {value!r}")


#: Hover: the autopilot brakes and holds (flag 0).
HOVER = Pcmd(0, 0, 0, 0, 0)


@dataclass(frozen=True)
class PcmdLimits:
    """The drone's piloting settings that 100 % refers to.

    Defaults are the Bebop 2's factory settings: max tilt 15°, max vertical
    speed 1 m/s, max rotation speed 100°/s.
    """

    max_tilt_rad: float = float(np.radians(15.0))
    max_vertical_speed_mps: float = 1.0
    max_yaw_rate_radps: float = float(np.radians(100.0))

    def __post_init__(self) -> None:
        if not (0 < self.max_tilt_rad < np.pi / 2):
            raise ValueError("max_tilt_rad must be in (0, pi/2)")
        if self.max_vertical_speed_mps <= 0 or self.max_yaw_rate_radps <= 0:
            raise ValueError("max_vertical_speed_mps and max_yaw_rate_radps must be positive")


@dataclass(frozen=True)
class VelocityMapParams:
    """Parameters of the velocity -> PCMD map.

    Attributes
    ----------
    limits : PcmdLimits
        What 100 % means on the drone.
    drag_per_s : float
        Calibrated linear drag ``k`` (1/s) of the feed-forward tilt; the
        simulator's default drone has the same value.
    velocity_gain_per_s : float
        ``k_v`` (1/s) of the speed loop, used when a measured speed is given.
    deadband_mps : float
        Below this commanded and measured horizontal speed the map sends flag 0
        and lets the autopilot hold position (0, the default, never does: the
        speed loop holds the drone itself).
    integral_gain_per_s2 : float
        ``k_iv`` of ``VelocityLoop``'s integral on the speed error.
    integral_limit_mps2 : float
        Bound on that integral's acceleration (anti-windup; ~2 m/s of wind).
    """

    limits: PcmdLimits = field(default_factory=PcmdLimits)
    drag_per_s: float = 0.5
    velocity_gain_per_s: float = 2.5
    deadband_mps: float = 0.0
    integral_gain_per_s2: float = 4.0
    integral_limit_mps2: float = 1.5

    def __post_init__(self) -> None:
        values = (
            self.drag_per_s,
            self.velocity_gain_per_s,
            self.deadband_mps,
            self.integral_gain_per_s2,
            self.integral_limit_mps2,
        )
        if min(values) < 0:
            raise ValueError("VelocityMapParams values must all be >= 0")


def _percent(value: float, full_scale: float) -> int:
    return int(np.clip(np.rint(100.0 * value / full_scale), -100, 100))


def velocity_to_pcmd(
    v_body: ArrayLike,
    params: VelocityMapParams | None = None,
    *,
    measured_velocity_b: ArrayLike | None = None,
    extra_accel_b: ArrayLike | None = None,
) -> Pcmd:
    """Map a body FLU command ``(vx, vy, vz, ωz)`` (m/s, rad/s) to a PCMD.

    Parameters
    ----------
    v_body : (4,) array_like
        Commanded body velocity and yaw rate (ωz positive CCW).
    params : VelocityMapParams, optional
    measured_velocity_b : (2,) array_like, optional
        Measured horizontal ground velocity in body axes ``(vx, vy)``; enables
        the speed loop.
    extra_accel_b : (2,) array_like, optional
        An acceleration to add (m/s², body axes): ``VelocityLoop``'s integral.
    """
    p = params or VelocityMapParams()
    v = np.asarray(v_body, dtype=np.float64)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ValueError(f"v_body must be a finite (4,) vector, got {v!r}")
    a_b = p.drag_per_s * v[:2]
    measured = None
    if measured_velocity_b is not None:
        measured = np.asarray(measured_velocity_b, dtype=np.float64)
        if measured.shape != (2,) or not np.all(np.isfinite(measured)):
            raise ValueError(f"measured_velocity_b must be a finite (2,) vector, got {measured!r}")
        a_b = a_b + p.velocity_gain_per_s * (v[:2] - measured)
    if extra_accel_b is not None:
        a_b = a_b + np.asarray(extra_accel_b, dtype=np.float64)[:2]
    lim = p.limits
    pitch = _percent(float(np.arctan(a_b[0] / GRAVITY_MPS2)), lim.max_tilt_rad)
    roll = _percent(-float(np.arctan(a_b[1] / GRAVITY_MPS2)), lim.max_tilt_rad)  # vy left -> roll -
    yaw = _percent(-float(v[3]), lim.max_yaw_rate_radps)  # CCW positive -> PCMD yaw negative
    gaz = _percent(float(v[2]), lim.max_vertical_speed_mps)
    speed = float(np.hypot(v[0], v[1]))
    still = measured is None or float(np.hypot(*measured)) <= p.deadband_mps
    flag = 0 if (speed <= p.deadband_mps and still and p.deadband_mps > 0) else 1
    if flag == 0:
        roll = pitch = 0
    return Pcmd(flag, roll, pitch, yaw, gaz)


class VelocityLoop:
    """``velocity_to_pcmd`` plus an integral on the measured speed error (the bridge's loop).

    Call ``update`` at the PCMD rate with the newest command and the newest
    speed reading (``None`` until the drone has reported one); ``reset`` on
    take-off, landing or hover.
    """

    def __init__(self, params: VelocityMapParams | None = None) -> None:
        self.params = params or VelocityMapParams()
        self._integral_mps2 = np.zeros(2)

    def reset(self) -> None:
        self._integral_mps2 = np.zeros(2)

    def update(self, v_body: ArrayLike, measured_velocity_b: ArrayLike | None, dt_s: float) -> Pcmd:
        """One PCMD for the command ``v_body`` (4,), ``dt_s`` after the previous one."""
        p = self.params
        v = np.asarray(v_body, dtype=np.float64)
        if measured_velocity_b is not None and dt_s > 0 and v.shape == (4,):
            err = v[:2] - np.asarray(measured_velocity_b, dtype=np.float64)[:2]
            self._integral_mps2 = np.clip(
                self._integral_mps2 + p.integral_gain_per_s2 * err * float(dt_s),
                -p.integral_limit_mps2,
                p.integral_limit_mps2,
            )
        return velocity_to_pcmd(
            v, p, measured_velocity_b=measured_velocity_b, extra_accel_b=self._integral_mps2
        )
