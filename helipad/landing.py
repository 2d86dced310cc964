"""Landing logic: when to servo, descend, land, search and abort.

A phase machine (``schemas.phases.Phase``) around an ``IbvsController``: one
method per phase, each saying what that phase does with a track message (or
with none). The logic keeps its own estimate of the pad (``PadEstimate``): the
servo's offset from its goal, and the pad's velocity from its own filter
(``helipad.pad_estimate``: each look at the pad against the commands flown).
All durations are measured in message time (``stamp_ns``, through
``DwellTimer``); nothing reads a clock. How the thresholds were chosen is in
docs/servo.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.delay import CommandHistory, predict_features
from helipad.ibvs import ERROR_METRIC, IbvsController, IbvsOutput, IbvsParams
from helipad.pad_estimate import OwnMotion, PadFilterParams, PadVelocityFilter, look_at_pad
from helipad.reference import Reference
from schemas.phases import Phase


@dataclass(frozen=True)
class LandingParams:
    """Thresholds of the landing logic (how they were chosen: docs/servo.md).

    Attributes
    ----------
    land_error : float
        Filtered ``‖s - s*‖`` below which the final approach may start: "close
        and steady" (0.1 is about 3 cm or 8° at the 1 m reference with the
        paper's pad); the descent keeps servoing and the settle decides the
        landing.
    dwell_s : float
        How long the filtered error must stay below ``land_error``.
    error_filter_s : float
        Time constant of the first-order filter on ``‖s - s*‖``.
    descent_speed_mps : float
        Descent rate of the final approach.
    descent_offset_m : float
        The descent pauses while the servo's lateral pose error ``(L⁺e)_xy``
        (metres, the same at every height) exceeds this.
    land_altitude_m : float
        Measured altitude at which the land command is issued.
    blind_altitude_m : float
        Below this a lost track continues blind (or lands, over a still pad
        once on target or settled) instead of aborting: with the nose camera
        the H leaves the image near the ground, an expected loss.
    blind_timeout_s : float
        Longest blind descent before aborting.
    settle_altitude_m : float
        On the way down, the height (H still in full view) at which the
        descent pauses until the drone is on target.
    settle_slowdown_m : float
        Over this last stretch above the settle height the descent slows down
        linearly, to a quarter of ``descent_speed_mps`` at the least, so the
        drone stops at the settle height rather than below it.
    settle_timeout_s : float
        Longest such pause; then the servoed descent goes on.
    settle_dwell_s : float
        How long it must stay on target before the land command.
    land_brake_s : float
        Time constant with which the drone's own land manoeuvre brakes its
        ground speed: it comes down about ``offset + land_brake_s · relative
        speed`` from where it was.
    land_offset_m, land_yaw_deg : float
        "On target": that predicted touchdown offset and the yaw error below these.
    blind_min_speed_mps : float
        A pad-velocity estimate slower than this means a still pad (the
        estimate's own noise is a few cm/s).
    search_hold_s, search_climb_mps, search_max_altitude_m : float
        The search pattern: hold, then climb slowly, bounded.
    search_follow_s : float
        A track lost over a moving pad: for this long the search (and an
        abort's climb) flies the pad's estimated velocity instead of holding
        still, so the pad comes back into the widening view.
    abort_climb_mps, abort_climb_s : float
        The abort manoeuvre.
    altitude_timeout_s : float
        An altitude older than this is stale: the controller holds still.
    compensate_delay : bool
        Bring each feature set forward from its capture to the time of the step
        (``helipad.delay``), and hold (the pad's estimated velocity, no descent)
        when the newest features are older than ``max_feature_age_s``. Needs
        ``step(..., now_ns=)``. On by default (docs/evaluation.md has what it is
        worth on the ``bebop`` scenario).
    max_feature_age_s : float
        Features older than this are not predicted forward (too far) but held on.
    command_delay_s : float
        How long after it is issued a velocity command is flown (the command
        path), for the prediction.
    view_margin : (float, float)
        Visibility guard of the servoing phase, in normalised image units: the
        IBVS descent (vz < 0) is scaled down linearly from 1 when the features
        are ``view_margin[1]`` or more inside the image border to 0 when they are
        ``view_margin[0]`` from it (descending shrinks the view on the ground).
    """

    land_error: float = 0.1
    dwell_s: float = 0.5
    error_filter_s: float = 0.3
    descent_speed_mps: float = 0.35
    descent_offset_m: float = 0.06
    land_altitude_m: float = 0.2
    blind_altitude_m: float = 0.8
    blind_timeout_s: float = 2.0
    blind_min_speed_mps: float = 0.05
    settle_altitude_m: float = 0.8
    settle_slowdown_m: float = 0.2
    settle_timeout_s: float = 8.0
    settle_dwell_s: float = 0.2
    land_brake_s: float = 0.5
    land_offset_m: float = 0.012
    land_yaw_deg: float = 1.0
    search_hold_s: float = 1.0
    search_follow_s: float = 2.0
    search_climb_mps: float = 0.2
    search_max_altitude_m: float = 6.0
    abort_climb_mps: float = 0.4
    abort_climb_s: float = 2.0
    altitude_timeout_s: float = 1.0
    compensate_delay: bool = True
    max_feature_age_s: float = 0.5
    command_delay_s: float = 0.05
    view_margin: tuple[float, float] = (0.05, 0.15)

    def __post_init__(self) -> None:
        if not self.land_error > 0:
            raise ValueError("need land_error > 0")
        if (
            min(
                self.descent_offset_m,
                self.land_offset_m,
                self.land_yaw_deg,
                self.settle_slowdown_m,
                self.settle_dwell_s,
            )
            <= 0
        ):
            raise ValueError(
                "descent_offset_m, land_offset_m, land_yaw_deg, settle_slowdown_m "
                "and settle_dwell_s must be > 0"
            )
        if not 0 < self.land_altitude_m < self.blind_altitude_m:
            raise ValueError("need 0 < land_altitude_m < blind_altitude_m")
        positive = (
            self.dwell_s,
            self.error_filter_s,
            self.descent_speed_mps,
            self.blind_timeout_s,
            self.search_climb_mps,
            self.abort_climb_mps,
            self.altitude_timeout_s,
        )
        if min(positive) <= 0 or self.search_hold_s < 0 or self.abort_climb_s < 0:
            raise ValueError("durations and speeds must be positive")
        if not (self.max_feature_age_s > 0 and self.command_delay_s >= 0):
            raise ValueError("need max_feature_age_s > 0 and command_delay_s >= 0")
        if not 0 <= self.view_margin[0] < self.view_margin[1]:
            raise ValueError("view_margin must satisfy 0 <= low < high")


@dataclass(frozen=True)
class Decision:
    """What the controller asks for after one message.

    Attributes
    ----------
    phase : Phase
        The phase after this message.
    v_body : (4,) ndarray
        Body FLU velocity ``(vx, vy, vz, ωz)`` to fly (m/s, rad/s, ωz CCW +).
    land : bool
        Issue the land command now (true exactly once).
    error_norm : float
        ``‖s - s*‖`` of this step, NaN when there were no features.
    gain : float
        The servo gain λ used, NaN when not servoing.
    reason : str
        Why the phase is what it is (for the status message and logs).
    metric : str
        Name of the error metric.
    """

    phase: Phase
    v_body: NDArray[np.float64]
    land: bool = False
    error_norm: float = float("nan")
    gain: float = float("nan")
    reason: str = ""
    metric: str = ERROR_METRIC


_ZERO = np.zeros(4)
_SERVOED = (Phase.SERVOING, Phase.LANDING)


class DwellTimer:
    """Message time since something started (or since a condition began to hold)."""

    def __init__(self) -> None:
        self.since_ns: int | None = None

    def start(self, stamp_ns: int) -> None:
        """Start at ``stamp_ns`` unless already running."""
        if self.since_ns is None:
            self.since_ns = stamp_ns

    def stop(self) -> None:
        self.since_ns = None

    def elapsed_s(self, stamp_ns: int) -> float:
        """Seconds since the start (0 when not running)."""
        return 0.0 if self.since_ns is None else (stamp_ns - self.since_ns) * 1e-9

    def held(self, stamp_ns: int, condition: bool, duration_s: float) -> bool:
        """Whether ``condition`` has held for ``duration_s``; a false one restarts the wait."""
        if not condition:
            self.stop()
            return False
        self.start(stamp_ns)
        return self.elapsed_s(stamp_ns) >= duration_s


@dataclass
class PadEstimate:
    """What the landing logic knows of the pad.

    Attributes
    ----------
    offset_camera : (4,) ndarray
        The camera's pose error ``L⁺e`` at the last servo step (m, m, m, rad,
        camera frame).
    rate_camera : (4,) ndarray
        Its rate: the camera's velocity relative to the pad.
    velocity_camera : (4,) ndarray
        The pad's velocity as a camera twist ``(vX, vY, 0, 0)``, from the landing's
        own filter (``PadVelocityFilter``); zero before it has a track.
    """

    offset_camera: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    rate_camera: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    velocity_camera: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))

    def update(self, out: IbvsOutput) -> None:
        """Take one servo step's measurements of the offset."""
        self.offset_camera = out.pose_error
        self.rate_camera = out.pose_error_rate


class _LowPass:
    """First-order filter in message time; the first value passes through."""

    def __init__(self, time_constant_s: float) -> None:
        self._tau_s = time_constant_s
        self._value: float | None = None
        self._stamp_ns = 0

    def update(self, stamp_ns: int, value: float) -> float:
        if self._value is None:
            self._value = value
        else:
            dt_s = max((stamp_ns - self._stamp_ns) * 1e-9, 0.0)
            a = float(np.exp(-dt_s / self._tau_s))
            self._value = a * self._value + (1 - a) * value
        self._stamp_ns = stamp_ns
        return self._value


class _Approach:
    """The final approach's own state, fresh each time it starts."""

    def __init__(self) -> None:
        self.settle = DwellTimer()  # since the settle height was reached
        self.on_target = DwellTimer()  # the settle dwell
        self.settled = False  # the settle is over: descending on
        self.blind = DwellTimer()  # since the track was lost low down


Track = NDArray[np.float64] | None
_PhaseMethod = Callable[["LandingController", int, Track, float], Decision]


class LandingController:
    """The phase machine around an ``IbvsController``.

    Feed it ``on_altitude`` readings and one ``step`` per track message (with
    ``None`` for no track); act on the returned ``Decision``.
    """

    def __init__(
        self,
        reference: Reference,
        ibvs: IbvsParams | None = None,
        params: LandingParams | None = None,
        camera: CameraIntrinsics = BEBOP2,
        pad_filter: PadFilterParams | None = None,
    ) -> None:
        self.reference = reference
        lo = camera.normalise([0.0, 0.0])
        hi = camera.normalise([camera.width_px - 1.0, camera.height_px - 1.0])
        self._image_bounds_xy = (lo, hi)
        self.params = params or LandingParams()
        self.servo = IbvsController(ibvs)
        self._commands = CommandHistory()
        self._pad_filter = PadVelocityFilter(pad_filter)
        self._own_motion = OwnMotion(
            self._pad_filter.params.drone_lag_s,
            self.params.command_delay_s,
            self.servo.robot.to_camera,
        )
        self._events: list[str] = []
        self._phase = Phase.SEARCHING
        self._phase_timer = DwellTimer()
        self._pad = PadEstimate()
        self._reference: Reference | None = None  # the symmetric variant chosen for this track
        self._follow_v: NDArray[np.float64] | None = None  # a lost moving pad's body (vx, vy)
        self._follow_timer = DwellTimer()
        self._error = _LowPass(self.params.error_filter_s)
        self._dwell = DwellTimer()  # servoing: the filtered error below land_error
        self._approach = _Approach()
        self._altitude_m: float | None = None
        self._altitude_ns: int | None = None
        self._features_ns: int | None = None  # capture stamp of the newest features stepped on

    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def pad(self) -> PadEstimate:
        """The landing logic's estimate of the pad's offset and motion."""
        return self._pad

    @property
    def events(self) -> list[str]:
        """Phase transitions so far, ``"from->to"`` (for tests and logs)."""
        return list(self._events)

    def on_altitude(self, stamp_ns: int, z_m: float) -> None:
        """An altitude reading (metres above the pad plane)."""
        if not (np.isfinite(z_m) and z_m >= 0):
            raise ValueError(f"z_m must be a finite height >= 0, got {z_m!r}")
        self._altitude_m, self._altitude_ns = float(z_m), int(stamp_ns)

    def step(
        self, stamp_ns: int, points_xy: ArrayLike | None, *, now_ns: int | None = None
    ) -> Decision:
        """One track message: the 12 normalised features (label order) or ``None``.

        ``stamp_ns`` is the frame's capture time; ``now_ns`` (message time, at or after
        it) the time of this step, when its command goes out. Given, and with
        ``compensate_delay``, the features are predicted forward over ``now - stamp``.
        """
        stamp_ns = int(stamp_ns)
        now = stamp_ns if now_ns is None else max(int(now_ns), stamp_ns)
        self._phase_timer.start(stamp_ns)
        if self._phase is Phase.LANDED:
            return self._landed()
        pts = None if points_xy is None else np.asarray(points_xy, dtype=np.float64)
        if pts is not None and pts.shape != self.reference.xy.shape:
            raise ValueError(
                f"points_xy must have shape {self.reference.xy.shape}, got {pts.shape}"
            )
        z = self._altitude(stamp_ns)
        if z is None:
            return self._sent(
                now, Decision(self._phase, _ZERO.copy(), reason="no fresh altitude: holding")
            )
        if pts is None:
            self._features_ns = None
            return self._sent(now, self._decide(stamp_ns, None, z))
        self._features_ns = stamp_ns
        if self._phase in _SERVOED and self._reference is not None:
            self._look(stamp_ns, pts, z)
        if not self.params.compensate_delay or now_ns is None:
            return self._sent(now, self._decide(stamp_ns, pts, z))
        age_s = (now - stamp_ns) * 1e-9
        if age_s > self.params.max_feature_age_s and self._phase in _SERVOED:
            return self._sent(now, self._hold(age_s))
        if self._phase in _SERVOED:  # a first view has no command to predict with
            pts, z = self._predict(pts, z, stamp_ns, now)
        return self._sent(now, self._decide(now, pts, z))

    def idle(self, now_ns: int) -> Decision | None:
        """No new frame by ``now_ns``: a hold once the newest features are too old, else None.

        With ``compensate_delay`` off, always None (the last command goes on being flown).
        """
        p = self.params
        if not p.compensate_delay or self._features_ns is None or self._phase not in _SERVOED:
            return None
        age_s = (int(now_ns) - self._features_ns) * 1e-9
        if age_s <= p.max_feature_age_s:
            return None
        return self._sent(int(now_ns), self._hold(age_s))

    # -- the phases ----------------------------------------------------------------------
    def _decide(self, stamp_ns: int, pts: Track, z: float) -> Decision:
        return _PHASE_METHODS[self._phase](self, stamp_ns, pts, z)

    def _searching(self, stamp_ns: int, pts: Track, z: float) -> Decision:
        """No track: hold for ``search_hold_s``, then climb (a wider view), bounded.

        A track lost over a moving pad is searched for along the pad's estimated
        velocity, for ``search_follow_s``, rather than where it was.
        """
        if pts is not None:
            return self._acquire(stamp_ns, pts, z)
        p = self.params
        follow = self._follow(stamp_ns)
        how = " after the pad" if follow.any() else ""
        if self._phase_timer.elapsed_s(stamp_ns) < p.search_hold_s or z >= p.search_max_altitude_m:
            v = np.array([follow[0], follow[1], 0.0, 0.0])
            return Decision(Phase.SEARCHING, v, reason=f"no track: holding{how}")
        return Decision(
            Phase.SEARCHING,
            np.array([follow[0], follow[1], p.search_climb_mps, 0.0]),
            reason=f"no track: climbing to widen the view{how}",
        )

    def _servoing(self, stamp_ns: int, pts: Track, z: float) -> Decision:
        """Full 4-DOF IBVS towards ``s*`` at the reference altitude (paper section 5).

        When the error, low-passed over ``error_filter_s``, has stayed below
        ``land_error`` for ``dwell_s``, the final approach starts. A lost track
        is searched for.
        """
        ref = self._reference
        if pts is None:
            self._lose_track()
            self._enter(Phase.SEARCHING, stamp_ns)
            return self._searching(stamp_ns, None, z)
        if ref is None:
            return self._acquire(stamp_ns, pts, z)
        p = self.params
        out = self._servo_step(pts, max(z, 1e-3), ref.xy, ref.z_m, stamp_ns)
        v = self._fed_forward(out)
        if v[2] < 0:
            v[2] *= self._descent_scale(pts)
        close = self._error.update(stamp_ns, out.error_norm) < p.land_error
        if self._dwell.held(stamp_ns, close, p.dwell_s):
            self._enter(Phase.LANDING, stamp_ns)
            return Decision(
                Phase.LANDING,
                v,
                error_norm=out.error_norm,
                gain=out.gain,
                reason="error below threshold: descending",
            )
        return Decision(
            Phase.SERVOING, v, error_norm=out.error_norm, gain=out.gain, reason="servoing"
        )

    def _landing(self, stamp_ns: int, pts: Track, z: float) -> Decision:
        """The final approach, flown by the servo.

        ``vz`` is imposed by a descent law (``descent_speed_mps``, paused while the
        lateral pose error exceeds ``descent_offset_m``); x, y and yaw keep servoing
        towards ``s*`` rescaled to the current depth, with the pad's estimated velocity
        fed forward (``_fed_forward``) and the servo's integral taking up the rest (the
        drone's own land manoeuvre would let a moving pad slide away). At
        ``settle_altitude_m`` the descent pauses until the drone is on target for
        ``settle_dwell_s``; over a still pad the land command is issued there, else
        (or after ``settle_timeout_s``) the servoed descent goes on, to
        ``land_altitude_m``. A lost track: see ``_landing_blind``.
        """
        ref = self._reference
        if pts is None:
            return self._landing_blind(stamp_ns, z)
        if ref is None:
            return self._acquire(stamp_ns, pts, z)
        p, a = self.params, self._approach
        a.blind.stop()
        # The gate and the settle read the lateral pose error (metres), not ‖e‖: a noisy
        # altitude rescales s* and adds to ‖e‖ an error that is no offset.
        depth = max(z, 1e-3)
        vz_body = -p.descent_speed_mps if self._offset_m() < p.descent_offset_m else 0.0
        if not a.settled:  # slow down into the settle height: stop there, not 10 cm below
            above_m = z - p.settle_altitude_m
            vz_body *= float(np.clip(above_m / p.settle_slowdown_m, 0.25, 1.0))
        if z <= p.settle_altitude_m:
            if self._settle(stamp_ns):
                self._enter(Phase.LANDED, stamp_ns)
                return Decision(
                    Phase.LANDED,
                    _ZERO.copy(),
                    land=True,
                    reason="settled over a still pad: land issued",
                )
            if not a.settled:
                vz_body = 0.0  # last look before the blind part: settle first
        out = self._servo_step(pts, depth, ref.at_depth(depth), depth, stamp_ns, vz_body=vz_body)
        v = self._fed_forward(out)
        return self._maybe_land(stamp_ns, z, v, out.error_norm, out.gain, "final approach")

    def _landing_blind(self, stamp_ns: int, z: float) -> Decision:
        """The track lost in the final approach.

        Below ``blind_altitude_m`` the H may no longer fit in the image: over a
        still pad the land command is issued at once if the last look was on
        target or the settle is over; over a moving one the drone descends on the
        pad filter's velocity and carried-forward offset (``_blind_velocity``), for at
        most ``blind_timeout_s``, whatever the altitude reads meanwhile. Otherwise it
        is an abort.
        """
        p, a = self.params, self._approach
        still = self._pad_still()
        # Once begun, the blind descent runs its course: a noisy altitude back above
        # blind_altitude_m is no reason to abort it (oracle `full` seed 1001 did, 0.13 s in).
        begun = a.blind.since_ns is not None
        if begun or (
            z <= p.blind_altitude_m and not (still and not (a.settled or self._on_target()))
        ):
            a.blind.start(stamp_ns)
            if a.blind.elapsed_s(stamp_ns) <= p.blind_timeout_s:
                if still:
                    self._enter(Phase.LANDED, stamp_ns)
                    return Decision(
                        Phase.LANDED,
                        _ZERO.copy(),
                        land=True,
                        reason="blind over a still pad: land issued",
                    )
                v = self._blind_velocity(stamp_ns)
                return self._maybe_land(
                    stamp_ns, z, v, float("nan"), float("nan"), "blind final descent"
                )
        self._lose_track()
        self._enter(Phase.ABORTED, stamp_ns)
        return self._aborted(stamp_ns, None, z)

    def _fed_forward(self, out: IbvsOutput) -> NDArray[np.float64]:
        """The servo's command plus the pad's estimated velocity, over a pad seen moving.

        The servo's integral is then left only the estimate's residual to take up, so a
        fast pad is caught up without the proportional lag that can keep the integral
        from ever starting (its window is on ``‖e‖·Z``).
        """
        slow = self._pad_filter.params.feed_forward_min_speed_mps
        if float(np.hypot(*self._pad.velocity_camera[:2])) < slow:
            return out.v_body.copy()
        v_cam = out.v_camera + self._pad.velocity_camera
        v_cam, _ = self.servo.robot.saturate(v_cam)
        v = self.servo.robot.to_body(v_cam)
        v[2] = out.v_body[2]
        return v

    def _blind_velocity(self, stamp_ns: int) -> NDArray[np.float64]:
        """The blind descent's command: the pad's velocity, plus the servo's gain on the
        offset from the goal that the filter carries forward over the commands flown."""
        f, ref = self._pad_filter, self._reference
        moved = self._own_motion.advance(self._commands, stamp_ns)
        f.coast(stamp_ns, moved, self._own_motion.transient_m)
        v_cam = f.velocity_camera()
        if f.ready and ref is not None:
            # Where the pad is seen from the goal pose (s*'s centroid, in metres).
            goal_c = f.to_camera(ref.z_m * ref.xy.mean(axis=0))
            v_cam = v_cam + self.servo.params.gain.c * (f.offset_camera() - goal_c)
        v, _ = self.servo.robot.saturate(np.array([v_cam[0], v_cam[1], 0.0, 0.0]))
        out = self.servo.robot.to_body(v)
        out[2] = -self.params.descent_speed_mps
        return out

    def _aborted(self, stamp_ns: int, pts: Track, z: float) -> Decision:
        """Stop, climb at ``abort_climb_mps`` for ``abort_climb_s``, then search.

        A track found again while climbing resumes servoing.
        """
        if pts is not None:
            return self._acquire(stamp_ns, pts, z)
        p = self.params
        follow = self._follow(stamp_ns)
        if self._phase_timer.elapsed_s(stamp_ns) < p.abort_climb_s:
            v = np.array([follow[0], follow[1], p.abort_climb_mps, 0.0])
            return Decision(Phase.ABORTED, v, reason="track lost in final approach: climbing back")
        self._enter(Phase.SEARCHING, stamp_ns)
        return self._searching(stamp_ns, None, z)

    def _landed(self, *_: object) -> Decision:
        """Land issued; nothing more is commanded."""
        return Decision(Phase.LANDED, _ZERO.copy(), reason="land issued")

    # -- shared by the phases ------------------------------------------------------------
    def _enter(self, phase: Phase, stamp_ns: int) -> None:
        if phase != self._phase:
            self._events.append(f"{self._phase}->{phase}")
        self._phase = phase
        self._phase_timer = DwellTimer()
        self._phase_timer.start(stamp_ns)
        self._error = _LowPass(self.params.error_filter_s)
        self._dwell = DwellTimer()
        self._approach = _Approach()

    def _acquire(self, stamp_ns: int, pts: NDArray[np.float64], z: float) -> Decision:
        """A track while not servoing: start afresh on it."""
        self._reset_servo()
        self._follow_v = None
        self._reference = self.reference.nearest(pts)
        if self._features_ns is not None:  # a look at the frame's capture time
            self._look(self._features_ns, pts, z)
        self._enter(Phase.SERVOING, stamp_ns)
        return self._servoing(stamp_ns, pts, z)

    def _servo_step(
        self,
        pts: NDArray[np.float64],
        z_m: float,
        ref_xy: NDArray[np.float64],
        ref_z_m: float,
        stamp_ns: int,
        *,
        vz_body: float | None = None,
    ) -> IbvsOutput:
        out = self.servo.step(pts, z_m, ref_xy, ref_z_m, stamp_ns, vz_body=vz_body)
        self._pad.update(out)
        return out

    def _reset_servo(self) -> None:
        self.servo.reset()
        self._pad_filter.reset()
        self._pad = PadEstimate()

    def _look(self, stamp_ns: int, pts: NDArray[np.float64], z: float) -> None:
        """One look at the pad (features as captured, at their capture stamp) for the filter."""
        ref = self._reference
        if ref is None:
            return
        moved = self._own_motion.advance(self._commands, stamp_ns)
        look = look_at_pad(pts, max(z, 1e-3), ref.xy, self._pad_filter.params)
        self._pad_filter.update(stamp_ns, look, moved, self._own_motion.transient_m)
        v = self._pad_filter.velocity_camera()
        self._pad.velocity_camera = np.array([v[0], v[1], 0.0, 0.0])

    def _lose_track(self) -> None:
        """Forget the servo state; keep a moving pad's velocity to follow while searching."""
        self._follow_v = None if self._pad_still() else self._pad_velocity_body()[:2].copy()
        self._follow_timer.stop()
        self._reset_servo()
        self._reference = None

    def _follow(self, stamp_ns: int) -> NDArray[np.float64]:
        """The pad velocity to fly while searching (zero over a still pad or once stale)."""
        if self._follow_v is None:
            return np.zeros(2)
        self._follow_timer.start(stamp_ns)
        if self._follow_timer.elapsed_s(stamp_ns) > self.params.search_follow_s:
            self._follow_v = None
            return np.zeros(2)
        return self._follow_v

    def _maybe_land(
        self, stamp_ns: int, z: float, v: NDArray[np.float64], err: float, gain: float, reason: str
    ) -> Decision:
        if z <= self.params.land_altitude_m:
            self._enter(Phase.LANDED, stamp_ns)
            return Decision(
                Phase.LANDED,
                _ZERO.copy(),
                land=True,
                error_norm=err,
                gain=gain,
                reason="land altitude reached: land issued",
            )
        return Decision(Phase.LANDING, v, error_norm=err, gain=gain, reason=reason)

    def _settle(self, stamp_ns: int) -> bool:
        """At the settle height: whether to land now; else updates ``settled`` (go on down)."""
        p, a = self.params, self._approach
        a.settle.start(stamp_ns)
        on_target = self._on_target()
        if a.settled:  # timed out, or settled over a moving pad: descending
            return on_target and self._pad_still()
        held = a.on_target.held(stamp_ns, on_target, p.settle_dwell_s)
        if held and self._pad_still():
            return True
        a.settled = held or a.settle.elapsed_s(stamp_ns) >= p.settle_timeout_s
        return False

    def _hold(self, age_s: float) -> Decision:
        """Stop relative to the pad: fly its estimated velocity, no descent."""
        ff = self._pad_velocity_body()
        v = np.array([ff[0], ff[1], 0.0, ff[3]])
        return Decision(self._phase, v, reason=f"features {age_s:.2f} s old: holding")

    def _predict(
        self, pts: NDArray[np.float64], z: float, stamp_ns: int, now_ns: int
    ) -> tuple[NDArray[np.float64], float]:
        # The drone flew the commands sent since the capture; the pad its estimated velocity.
        robot = self.servo.robot
        pad_cam = self._pad.velocity_camera
        delay_ns = int(self.params.command_delay_s * 1e9)
        segments = [
            (dt, robot.to_camera(v) - pad_cam)
            for dt, v in self._commands.segments(stamp_ns, now_ns, delay_ns)
        ]
        xy, z_pred = predict_features(pts, max(z, 1e-3), segments)
        return xy, z_pred

    def _sent(self, now_ns: int, decision: Decision) -> Decision:
        """Record the command this decision sends (for the prediction), then return it."""
        self._commands.add(now_ns, decision.v_body)
        return decision

    def _offset_m(self) -> float:
        """Lateral distance to the goal at the last servo step, metres."""
        return float(np.hypot(*self._pad.offset_camera[:2]))

    def _on_target(self) -> bool:
        # The drone's own land manoeuvre brakes its ground speed with a time constant of
        # about land_brake_s: it comes down near offset + land_brake_s * relative speed.
        pose, rate = self._pad.offset_camera, self._pad.rate_camera
        predicted = pose[:2] + self.params.land_brake_s * rate[:2]
        return float(np.hypot(*predicted)) < self.params.land_offset_m and abs(
            float(pose[3])
        ) < np.radians(self.params.land_yaw_deg)

    def _pad_velocity_body(self) -> NDArray[np.float64]:
        """The estimated pad velocity in the body frame (vx, vy, vz, ωz)."""
        return self.servo.robot.to_body(self._pad.velocity_camera)

    def _pad_still(self) -> bool:
        ff = self._pad_velocity_body()
        return float(np.hypot(ff[0], ff[1])) < self.params.blind_min_speed_mps

    def _descent_scale(self, pts: NDArray[np.float64]) -> float:
        lo, hi = self._image_bounds_xy
        margin = float(min(np.min(pts - lo), np.min(hi - pts)))
        m0, m1 = self.params.view_margin
        return float(np.clip((margin - m0) / (m1 - m0), 0.0, 1.0))

    def _altitude(self, stamp_ns: int) -> float | None:
        if self._altitude_m is None or self._altitude_ns is None:
            return None
        if (stamp_ns - self._altitude_ns) * 1e-9 > self.params.altitude_timeout_s:
            return None
        return self._altitude_m


_PHASE_METHODS: dict[Phase, _PhaseMethod] = {
    Phase.SEARCHING: LandingController._searching,
    Phase.SERVOING: LandingController._servoing,
    Phase.LANDING: LandingController._landing,
    Phase.LANDED: LandingController._landed,
    Phase.ABORTED: LandingController._aborted,
}
