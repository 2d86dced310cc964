"""One settings object for the servo and the landing: what ``helipad eval`` and the live
``ibvs`` service both fly.

``ServoSettings`` is flat (numbers, strings, tuples) so the service settings layer
(``services.common.settings``: defaults < ``config/helipad.yaml`` < ``HELIPAD_*`` < flags)
fills it like any other setting; ``ibvs_params()``, ``landing_params()`` and ``mount()``
turn it into the library's parameter sets. Every default comes from those parameter
sets, so it is stated once.

A *law* is a preset of the law-dependent options (gain, interaction matrix, integral and
damping gains): ``ours`` (the default), ``paper`` (the paper's plain law) or an ablation
of ours (``LAW_DESCRIPTIONS``). Those options default to ``None``, "the law's value"; a
value given overrides the law's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, cast

from helipad.ibvs import BEBOP2_MOUNT, CameraMount, Gain, IbvsParams, InteractionChoice
from helipad.landing import LandingParams

#: Servo laws: ours, the paper's, and ours without one option each (an ablation).
LAW_DESCRIPTIONS = {
    "ours": "adaptive gain, mean L, integral (yaw windowed) and damping terms",
    "paper": "the paper's plain law: constant gain 1, current L, no integral, no damping",
    "ours-constant-gain": "ours with the paper's constant gain 1",
    "ours-current-l": "ours with L at the current features",
    "ours-no-integral": "ours without the integral term",
    "ours-no-damping": "ours without the damping (derivative) term",
}
LAWS = tuple(LAW_DESCRIPTIONS)


def ibvs_params_for_law(law: str) -> IbvsParams:
    """The ``IbvsParams`` of a law of ``LAW_DESCRIPTIONS``."""
    ours = IbvsParams()
    variants = {
        "ours": ours,
        "paper": IbvsParams.paper(),
        "ours-constant-gain": replace(ours, gain=Gain.constant(1.0)),
        "ours-current-l": replace(ours, interaction="current"),
        "ours-no-integral": replace(ours, integral_gain=0.0),
        "ours-no-damping": replace(ours, derivative_gain=0.0),
    }
    if law not in variants:
        raise ValueError(f"law must be one of {', '.join(variants)}, got {law!r}")
    return variants[law]


_IBVS = IbvsParams()
_LAND = LandingParams()

#: Allowed range of each numeric servo setting: (low, high, low excluded); high included.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "gain_at_zero": (0.0, 10.0, True),
    "gain_at_infinity": (0.0, 10.0, True),
    "gain_slope": (0.0, 100.0, False),
    "integral_gain": (0.0, 5.0, False),
    "derivative_gain": (0.0, 2.0, False),
    "max_speed_xy_mps": (0.0, 5.0, True),
    "max_vz_mps": (0.0, 3.0, True),
    "max_yaw_rate_radps": (0.0, 3.5, True),
    "integral_window": (0.0, 100.0, True),
    "integral_yaw_window": (0.0, math.pi, True),
    "integral_limit_xy_mps": (0.0, 5.0, False),
    "integral_limit_yaw_radps": (0.0, 3.5, False),
    "derivative_filter_s": (0.0, 5.0, True),
    "mount_yaw_deg": (-180.0, 180.0, False),
    "reference_altitude_m": (0.3, 20.0, True),
    "landing_yaw_deg": (-180.0, 180.0, False),
}
#: Landing thresholds: lengths, speeds and durations, >= 0 and at most this (the
#: cross-field rules of ``LandingParams`` are checked on top).
_LANDING_MAX = 600.0


def check_mount_offset(offset_m: tuple[float, ...]) -> None:
    """``mount_offset_m``'s rule, for every setting of that name (the servo's, the
    bridge's): three values within 1 m of the drone's centre."""
    if len(offset_m) != 3 or not all(abs(float(v)) <= 1.0 for v in offset_m):
        raise ValueError(f"mount_offset_m: must be 3 values in [-1, 1] m, got {offset_m!r}")


@dataclass(frozen=True)
class ServoSettings:
    """Servo law, limits, camera mount and landing thresholds.

    Attributes
    ----------
    law : str
        Preset of the law-dependent options below (``LAW_DESCRIPTIONS``), default ``ours``.
    gain_at_zero, gain_at_infinity, gain_slope : float or None
        The adaptive gain ``λ(0)``, ``λ(∞)`` (1/s) and ``-λ'(0)`` (``helipad.ibvs.Gain``);
        ``λ(0) == λ(∞)`` is a constant gain. None: the law's (ours 1.5, 0.8, 5; paper 1).
    interaction : str or None
        ``current``, ``desired`` or ``mean`` L. None: the law's (ours mean, paper current).
    integral_gain, derivative_gain : float or None
        ``k_i`` (1/s²) and ``k_d`` (s); 0 disables the term. None: the law's (ours 0.4, 0.2;
        paper 0).
    max_speed_xy_mps, max_vz_mps, max_yaw_rate_radps : float
        Bounds of the servo's body command (``IbvsParams.max_velocity``: 1, 0.5, 0.8).
    integral_window, integral_yaw_window : float
        Where the integral grows (``IbvsParams``: 2.5 and 0.05 rad).
    integral_limit_xy_mps, integral_limit_yaw_radps : float
        Anti-windup bounds of the integral contribution (``IbvsParams``: 0.6, 0.1).
    derivative_filter_s : float
        Time constant of the damping term's rate filter (0.1 s).
    mount_offset_m : tuple of 3 floats
        Camera centre in body FLU, metres; default the Bebop 2's nose camera,
        ``helipad.ibvs.BEBOP2_MOUNT`` (0.10 m forward).
    mount_yaw_deg : float
        Camera yaw about body z (CCW +), 0 when the image top points to the nose.
    reference_altitude_m : float
        Height of the drone's centre above the pad in the desired view ``s*`` (1 m).
    landing_yaw_deg : float
        Drone heading relative to the pad at touchdown (0: the H upright in the image).
    land_error ... view_margin
        The landing thresholds, each named and documented as in
        ``helipad.landing.LandingParams`` and with its default.
    """

    law: str = "ours"
    gain_at_zero: float | None = None
    gain_at_infinity: float | None = None
    gain_slope: float | None = None
    interaction: str | None = None
    integral_gain: float | None = None
    derivative_gain: float | None = None
    max_speed_xy_mps: float = _IBVS.max_velocity[0]
    max_vz_mps: float = _IBVS.max_velocity[2]
    max_yaw_rate_radps: float = _IBVS.max_velocity[3]
    integral_window: float = _IBVS.integral_window
    integral_yaw_window: float = _IBVS.integral_yaw_window
    integral_limit_xy_mps: float = _IBVS.integral_limit[0]
    integral_limit_yaw_radps: float = _IBVS.integral_limit[3]
    derivative_filter_s: float = _IBVS.derivative_filter_s
    mount_offset_m: tuple[float, ...] = BEBOP2_MOUNT.offset_m
    mount_yaw_deg: float = math.degrees(BEBOP2_MOUNT.yaw_rad)
    reference_altitude_m: float = 1.0
    landing_yaw_deg: float = 0.0
    # -- landing thresholds (helipad.landing.LandingParams) -----------------------------
    land_error: float = _LAND.land_error
    dwell_s: float = _LAND.dwell_s
    error_filter_s: float = _LAND.error_filter_s
    descent_speed_mps: float = _LAND.descent_speed_mps
    descent_offset_m: float = _LAND.descent_offset_m
    land_altitude_m: float = _LAND.land_altitude_m
    blind_altitude_m: float = _LAND.blind_altitude_m
    blind_timeout_s: float = _LAND.blind_timeout_s
    blind_min_speed_mps: float = _LAND.blind_min_speed_mps
    settle_altitude_m: float = _LAND.settle_altitude_m
    settle_slowdown_m: float = _LAND.settle_slowdown_m
    settle_timeout_s: float = _LAND.settle_timeout_s
    settle_dwell_s: float = _LAND.settle_dwell_s
    land_brake_s: float = _LAND.land_brake_s
    land_offset_m: float = _LAND.land_offset_m
    land_yaw_deg: float = _LAND.land_yaw_deg
    search_hold_s: float = _LAND.search_hold_s
    search_follow_s: float = _LAND.search_follow_s
    search_climb_mps: float = _LAND.search_climb_mps
    search_max_altitude_m: float = _LAND.search_max_altitude_m
    abort_climb_mps: float = _LAND.abort_climb_mps
    abort_climb_s: float = _LAND.abort_climb_s
    altitude_timeout_s: float = _LAND.altitude_timeout_s
    compensate_delay: bool = _LAND.compensate_delay
    max_feature_age_s: float = _LAND.max_feature_age_s
    command_delay_s: float = _LAND.command_delay_s
    view_margin: tuple[float, ...] = _LAND.view_margin

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:  # a service's settings class that also derives from this
            parent()
        if self.law not in LAW_DESCRIPTIONS:
            raise ValueError(f"law: must be one of {', '.join(LAWS)}, got {self.law!r}")
        if self.interaction not in (None, "current", "desired", "mean"):
            raise ValueError(
                f"interaction: must be current, desired or mean, got {self.interaction!r}"
            )
        for name, (lo, hi, lo_open) in _RANGES.items():
            _check_range(name, getattr(self, name), lo, hi, lo_open)
        for name in _LANDING_FIELDS:
            for v in _values(getattr(self, name)):
                _check_range(name, v, 0.0, _LANDING_MAX, False)
        check_mount_offset(self.mount_offset_m)
        if len(self.view_margin) != 2:
            raise ValueError(f"view_margin: must be 2 values, got {self.view_margin!r}")
        try:  # the cross-field rules of the parameter sets, named by their fields
            self.ibvs_params()
            self.landing_params()
        except ValueError as exc:
            raise ValueError(f"servo settings: {exc}") from None

    # -- to the library's parameter sets -----------------------------------------------
    def mount(self) -> CameraMount:
        """The camera extrinsic."""
        x, y, z = (float(v) for v in self.mount_offset_m)
        return CameraMount((x, y, z), math.radians(self.mount_yaw_deg))

    def gain(self) -> Gain:
        """The law's gain, with ``gain_at_zero``, ``_at_infinity``, ``_slope`` when given."""
        g = ibvs_params_for_law(self.law).gain
        at_zero = g.a + g.c if self.gain_at_zero is None else self.gain_at_zero
        at_inf = g.c if self.gain_at_infinity is None else self.gain_at_infinity
        slope = g.a * g.b if self.gain_slope is None else self.gain_slope
        if at_zero == at_inf:
            return Gain.constant(at_zero)
        if at_zero < at_inf:
            raise ValueError(f"gain_at_zero ({at_zero}) must be >= gain_at_infinity ({at_inf})")
        if slope <= 0:
            raise ValueError(
                "gain_slope: must be > 0 for an adaptive gain (gain_at_zero > gain_at_infinity)"
            )
        return Gain.adaptive(at_zero, at_inf, slope)

    def ibvs_params(self) -> IbvsParams:
        """The servo's ``IbvsParams``."""
        law = ibvs_params_for_law(self.law)
        return replace(
            law,
            gain=self.gain(),
            interaction=(
                law.interaction
                if self.interaction is None  # checked in __post_init__
                else cast(InteractionChoice, self.interaction)
            ),
            integral_gain=law.integral_gain if self.integral_gain is None else self.integral_gain,
            derivative_gain=(
                law.derivative_gain if self.derivative_gain is None else self.derivative_gain
            ),
            max_velocity=(
                self.max_speed_xy_mps,
                self.max_speed_xy_mps,
                self.max_vz_mps,
                self.max_yaw_rate_radps,
            ),
            integral_window=self.integral_window,
            integral_yaw_window=self.integral_yaw_window,
            integral_limit=(
                self.integral_limit_xy_mps,
                self.integral_limit_xy_mps,
                law.integral_limit[2],
                self.integral_limit_yaw_radps,
            ),
            derivative_filter_s=self.derivative_filter_s,
            mount=self.mount(),
        )

    def landing_params(self) -> LandingParams:
        """The landing logic's ``LandingParams``."""
        values: dict[str, Any] = {name: getattr(self, name) for name in _LANDING_FIELDS}
        values["view_margin"] = tuple(float(v) for v in self.view_margin)
        return LandingParams(**values)

    def servo_part(self) -> ServoSettings:
        """Just the ``ServoSettings`` fields (of a service's settings that derive from it)."""
        return ServoSettings(**{f.name: getattr(self, f.name) for f in fields(ServoSettings)})


_LANDING_FIELDS = tuple(f.name for f in fields(LandingParams))


def _values(v: Any) -> tuple[Any, ...]:
    return tuple(v) if isinstance(v, tuple) else (v,)


def _check_range(name: str, value: Any, lo: float, hi: float, lo_open: bool) -> None:
    if value is None:
        return
    v = float(value)
    low_ok = v > lo if lo_open else v >= lo
    if not (math.isfinite(v) and low_ok and v <= hi):
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name}: must be in {bracket}{lo:g}, {hi:g}], got {value!r}")
