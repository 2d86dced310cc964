"""A Bebop-like quad-rotor flown by PCMD (docs/architecture.md §5.1).

Model (per axis, world frame, z up):

* attitude: the autopilot tracks the commanded tilt (``roll``/``pitch`` % of
  max tilt) with a first-order lag ``tilt_tau_s``; yaw rate and vertical speed
  (``yaw`` % of max yaw rate, ``gaz`` % of max vertical speed) likewise with
  ``yaw_tau_s`` and ``vz_tau_s``. Yaw + (PCMD) is clockwise, i.e. a negative
  FLU yaw rate.
* translation: tilt gives the horizontal acceleration ``g·tan(tilt)`` (pitch +
  nose down -> forward, roll + right side down -> right), against linear drag
  on the air-relative velocity, ``-k·(v - wind)``.
* flag 0 (hover): the autopilot picks the tilt that brakes the ground speed
  with time constant ``hover_brake_tau_s`` (it sees its ground speed by
  optical flow), within max tilt, and cancels the drag it has estimated: its
  estimate follows the true drag ``k·(v - wind)`` with the lag
  ``autopilot_drag_tau_s``, so a gust pushes it until the estimate catches up.
* flying states: ``landed`` -> ``takingoff`` (climb to ``takeoff_altitude_m``)
  -> ``hovering``/``flying`` -> ``landing`` (brake and descend at
  ``land_speed_mps``, the drone's own manoeuvre) -> ``landed`` when the
  camera is ``gear_height_m`` above the ground. Touching the ground while
  flying also lands.

Time comes in as ``dt_s`` arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.pcmd import GRAVITY_MPS2, HOVER, Pcmd, PcmdLimits

FLYING_STATES = ("landed", "takingoff", "hovering", "flying", "landing")


@dataclass(frozen=True)
class DroneParams:
    """Dynamics of the simulated drone (Bebop 2-like values).

    Attributes
    ----------
    limits : PcmdLimits
        What PCMD 100 % means.
    drag_per_s : float
        Linear drag ``k`` (1/s): ~13 m/s top speed at 35° tilt.
    tilt_tau_s, yaw_tau_s, vz_tau_s : float
        First-order lags of the attitude, yaw-rate and climb-rate loops.
    hover_brake_tau_s : float
        Ground-speed decay time constant in hover (flag 0) and while landing.
    takeoff_altitude_m, takeoff_speed_mps : float
        The take-off manoeuvre.
    land_speed_mps : float
        Descent speed of the drone's own landing manoeuvre.
    gear_height_m : float
        Camera height above the ground when standing on it.
    autopilot_drag_tau_s : float
        Lag of the autopilot's own estimate of the drag (wind) it cancels in
        hover and in its manoeuvres.
    """

    limits: PcmdLimits = field(default_factory=PcmdLimits)
    drag_per_s: float = 0.5
    tilt_tau_s: float = 0.12
    yaw_tau_s: float = 0.15
    vz_tau_s: float = 0.25
    hover_brake_tau_s: float = 0.5
    takeoff_altitude_m: float = 1.0
    takeoff_speed_mps: float = 0.6
    land_speed_mps: float = 0.5
    gear_height_m: float = 0.05
    autopilot_drag_tau_s: float = 0.5

    def __post_init__(self) -> None:
        taus = (
            self.tilt_tau_s,
            self.yaw_tau_s,
            self.vz_tau_s,
            self.hover_brake_tau_s,
            self.autopilot_drag_tau_s,
        )
        if min(taus) <= 0:
            raise ValueError("time constants must be positive")
        if self.drag_per_s < 0 or self.land_speed_mps <= 0 or self.takeoff_speed_mps <= 0:
            raise ValueError("drag must be >= 0 and manoeuvre speeds positive")


@dataclass
class DroneState:
    """Mutable state of the simulated drone (world frame, z up, metres, radians).

    ``position_m`` is the camera-carrying body origin; its z is the height
    above the ground plane.
    """

    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    flying_state: str = "hovering"
    touchdown_s: float | None = None


def _lag(value: float, target: float, dt_s: float, tau_s: float) -> float:
    return target + (value - target) * float(np.exp(-dt_s / tau_s))


class Drone:
    """The drone: holds the last PCMD and integrates its response."""

    def __init__(self, state: DroneState, params: DroneParams | None = None) -> None:
        if state.flying_state not in FLYING_STATES:
            raise ValueError(f"flying_state must be one of {FLYING_STATES}")
        self.params = params or DroneParams()
        self.state = state
        self.state.position_m = np.asarray(state.position_m, dtype=np.float64).copy()
        self.state.velocity_mps = np.asarray(state.velocity_mps, dtype=np.float64).copy()
        self.pcmd: Pcmd = HOVER
        self.time_s = 0.0
        self._drag_estimate_mps2 = np.zeros(2)  # the autopilot's, world frame

    # -- commands ------------------------------------------------------------------------
    def command(self, pcmd: Pcmd) -> None:
        """A PCMD; ignored unless airborne and not in a manoeuvre."""
        if self.state.flying_state in ("hovering", "flying"):
            self.pcmd = pcmd
            self.state.flying_state = "flying" if pcmd.flag == 1 else "hovering"

    def land(self) -> None:
        """Start the drone's own landing manoeuvre."""
        if self.state.flying_state in ("hovering", "flying", "takingoff"):
            self.state.flying_state = "landing"
            self.pcmd = HOVER

    def takeoff(self) -> None:
        if self.state.flying_state == "landed":
            self.state.flying_state = "takingoff"
            self.state.touchdown_s = None
            self.pcmd = HOVER

    # -- integration ---------------------------------------------------------------------
    def step(self, dt_s: float, wind_mps: ArrayLike = (0.0, 0.0)) -> None:
        """Advance ``dt_s`` seconds with a horizontal wind ``(2,)`` m/s (world frame)."""
        if dt_s <= 0:
            raise ValueError(f"dt_s must be positive, got {dt_s!r}")
        st, p = self.state, self.params
        self.time_s += dt_s
        if st.flying_state == "landed":
            return
        wind = np.asarray(wind_mps, dtype=np.float64)[:2]
        lim = p.limits
        c, s = np.cos(st.yaw_rad), np.sin(st.yaw_rad)

        v_xy = st.velocity_mps[:2]
        a = float(np.exp(-dt_s / p.autopilot_drag_tau_s))
        drag = p.drag_per_s * (v_xy - wind)
        self._drag_estimate_mps2 = a * self._drag_estimate_mps2 + (1 - a) * drag
        braking = self.pcmd.flag == 0 or st.flying_state in ("landing", "takingoff")
        if braking:
            a_w = -v_xy / p.hover_brake_tau_s + self._drag_estimate_mps2
            a_b = np.array([c * a_w[0] + s * a_w[1], -s * a_w[0] + c * a_w[1]])
            pitch_t = float(np.arctan(a_b[0] / GRAVITY_MPS2))
            roll_t = float(-np.arctan(a_b[1] / GRAVITY_MPS2))
            pitch_t = float(np.clip(pitch_t, -lim.max_tilt_rad, lim.max_tilt_rad))
            roll_t = float(np.clip(roll_t, -lim.max_tilt_rad, lim.max_tilt_rad))
        else:
            pitch_t = self.pcmd.pitch / 100.0 * lim.max_tilt_rad
            roll_t = self.pcmd.roll / 100.0 * lim.max_tilt_rad
        yaw_rate_t = -self.pcmd.yaw / 100.0 * lim.max_yaw_rate_radps
        vz_t = self.pcmd.gaz / 100.0 * lim.max_vertical_speed_mps
        if st.flying_state == "landing":
            yaw_rate_t, vz_t = 0.0, -p.land_speed_mps
        elif st.flying_state == "takingoff":
            yaw_rate_t, vz_t = 0.0, p.takeoff_speed_mps

        st.pitch_rad = _lag(st.pitch_rad, pitch_t, dt_s, p.tilt_tau_s)
        st.roll_rad = _lag(st.roll_rad, roll_t, dt_s, p.tilt_tau_s)
        st.yaw_rate_radps = _lag(st.yaw_rate_radps, yaw_rate_t, dt_s, p.yaw_tau_s)
        vz = _lag(float(st.velocity_mps[2]), vz_t, dt_s, p.vz_tau_s)

        # Tilt -> body acceleration (pitch + nose down: forward; roll + right down: right).
        a_bx = GRAVITY_MPS2 * np.tan(st.pitch_rad)
        a_by = -GRAVITY_MPS2 * np.tan(st.roll_rad)
        a_w = np.array([c * a_bx - s * a_by, s * a_bx + c * a_by])
        a_w = a_w - p.drag_per_s * (st.velocity_mps[:2] - wind)
        v_xy = st.velocity_mps[:2] + a_w * dt_s
        st.velocity_mps = np.array([v_xy[0], v_xy[1], vz])
        st.position_m = st.position_m + st.velocity_mps * dt_s
        st.yaw_rad = float((st.yaw_rad + st.yaw_rate_radps * dt_s + np.pi) % (2 * np.pi) - np.pi)

        if st.flying_state == "takingoff" and st.position_m[2] >= p.takeoff_altitude_m:
            st.flying_state = "hovering"
        if st.position_m[2] <= p.gear_height_m and st.flying_state != "takingoff":
            self._touch_down()

    def _touch_down(self) -> None:
        st = self.state
        st.position_m[2] = self.params.gear_height_m
        st.velocity_mps = np.zeros(3)
        st.roll_rad = st.pitch_rad = st.yaw_rate_radps = 0.0
        st.flying_state = "landed"
        st.touchdown_s = self.time_s
        self.pcmd = HOVER

    def velocity_body_xy(self) -> NDArray[np.float64]:
        """Horizontal ground velocity in body axes ``(vx forward, vy left)``."""
        c, s = np.cos(self.state.yaw_rad), np.sin(self.state.yaw_rad)
        v = self.state.velocity_mps
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])
