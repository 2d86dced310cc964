"""Landing logic: when to servo, descend, land, search and abort.

Phases (``PHASES``):

``searching``
    No track. Hold still for ``search_hold_s``, then climb at
    ``search_climb_mps`` (a wider view) up to ``search_max_altitude_m``. A
    track lost over a moving pad is searched for along the pad's estimated
    velocity, for ``search_follow_s``, rather than where it was.
``servoing``
    Full 4-DOF IBVS towards ``s*`` at the reference altitude (paper section 5).
    When the error, low-passed over ``error_filter_s`` (gusts and noise make
    the raw one flicker), has stayed below ``land_error`` for ``dwell_s`` of
    message time, the final approach starts.
``landing``
    The final approach. The paper issues the land command at the reference
    pose, but the drone's own land manoeuvre brakes and descends blind, so a
    pad moving at 0.3 m/s would slide ~0.3 m away during a 1 m descent. Here
    the descent is flown by the servo instead: ``vz`` is imposed by a descent
    law (``descent_speed_mps``, paused while the servo's lateral pose error
    exceeds ``descent_offset_m``) and x, y, yaw keep servoing towards ``s*``
    rescaled to the current depth (``Reference.at_depth``, exact for a nadir
    camera) with the integral term still feeding forward the pad's velocity.
    At ``settle_altitude_m``, still in full view, the descent pauses until the
    drone is *on target*: where its own land manoeuvre would put it down (the
    lateral offset plus ``land_brake_s`` times the speed relative to the pad)
    is within ``land_offset_m`` and the yaw within ``land_yaw_deg``, for
    ``settle_dwell_s``. Over a still pad (integral term below
    ``blind_min_speed_mps``) the land command is issued there: the autopilot
    holds its ground position on the way down by optical flow, at a far
    higher rate than the 5 Hz speed report our velocity loop has. Over a
    moving pad, or after ``settle_timeout_s``, the servoed descent goes on
    (and still lands over a still pad as soon as it is on target). Below
    ``blind_altitude_m`` the H may no longer fit in the image, so a lost track
    there is not an abort: over a still pad the land command is issued at
    once if the last look was on target or the settle is over (else it is an
    abort and a retry); over a moving one the drone continues on the integral term alone
    (the estimated pad velocity) for at most ``blind_timeout_s``. At
    ``land_altitude_m`` the land command is issued in any case.
``landed``
    Land issued; nothing more is commanded.
``aborted``
    Track lost during the final approach above ``blind_altitude_m`` (or blind
    for too long): stop, climb at ``abort_climb_mps`` for ``abort_climb_s``,
    then search. A track found again while climbing resumes servoing.

All durations are measured in message time (``stamp_ns``); nothing reads a clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.delay import CommandHistory, predict_features
from helipad.ibvs import ERROR_METRIC, IbvsController, IbvsParams
from helipad.reference import Reference

PHASES = ("searching", "servoing", "landing", "landed", "aborted")


@dataclass(frozen=True)
class LandingParams:
    """Thresholds of the landing logic.

    Attributes
    ----------
    land_error : float
        ``‖s - s*‖`` below which the final approach may start. 0.1 is about
        3 cm or 8° at the 1 m reference with the paper's pad (‖e‖ ≈ 3.5·δ/Z for
        a sideways offset δ over 12 points); the paper's code uses 0.5, i.e.
        ~15 cm: far too loose for a precise landing. The descent keeps
        servoing and the settle step below decides the landing, so this only
        has to say "close and steady"; tighter (0.06) keeps a drone in gusts
        hovering at the reference for tens of seconds.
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
        once on target or settled) instead of aborting. 0.8: with the Bebop 2's
        camera 0.10 m ahead of the centre (``helipad.ibvs.BEBOP2_MOUNT``), a
        centred drone loses the H off the image's bottom edge from about
        0.62 m (0.4 m with the camera at the centre), and a noisy altitude
        must not turn that expected loss into an abort.
    blind_timeout_s : float
        Longest blind descent before aborting.
    settle_altitude_m : float
        On the way down, the height (H still in full view) at which the
        descent pauses until the drone is on target (see ``landing`` above).
        0.8: with the Bebop 2's nose camera a centred drone sees the H's near
        end about 55 px from the image's bottom edge there (30 px at 0.7 m,
        where a gust's few centimetres push it out).
    settle_slowdown_m : float
        Over this last stretch above the settle height the descent slows down
        linearly, to a quarter of ``descent_speed_mps`` at the least, so the
        drone stops at the settle height rather than ~10 cm below it.
    settle_timeout_s : float
        Longest such pause; then the servoed descent goes on.
    settle_dwell_s : float
        How long it must stay on target before the land command.
    land_brake_s : float
        Time constant with which the drone's own land manoeuvre brakes its
        ground speed (the simulator's ``hover_brake_tau_s``): it comes down
        about ``offset + land_brake_s · relative speed`` from where it was.
    land_offset_m, land_yaw_deg : float
        "On target": that predicted touchdown offset and the yaw error below these.
    blind_min_speed_mps : float
        A pad-velocity estimate (the integral term) slower than this means a
        still pad: on one the integral holds a few cm/s of leftover from the
        approach, which would otherwise be flown blind for a second.
    search_hold_s, search_climb_mps, search_max_altitude_m : float
        The search pattern: hold, then climb slowly, bounded.
    search_follow_s : float
        A track lost over a moving pad (integral term at least
        ``blind_min_speed_mps``): for this long the search (and an abort's climb)
        flies the pad's estimated velocity instead of holding still, so the pad,
        which went on moving, comes back into the widening view.
    abort_climb_mps, abort_climb_s : float
        The abort manoeuvre.
    altitude_timeout_s : float
        An altitude older than this is stale: the controller holds still.
    compensate_delay : bool
        Bring each feature set forward from its capture to the time of the step
        (``helipad.delay``: the interaction matrix integrated over the commands sent
        since, less the pad's estimated velocity), and hold (the pad's estimated
        velocity, no descent) when the newest features are older than
        ``max_feature_age_s``. Needs the step's time (``step(..., now_ns=)``); with
        no ``now_ns`` nothing is predicted. False: the servo acts on the features
        as captured and flies its last command until the next frame (the default:
        the live service's step time is the newest stamp of any input, which depends
        on arrival order, so a replay would not reproduce the commands:
        docs/architecture.md §4.4).
    max_feature_age_s : float
        Features older than this are not predicted forward (too far) but held on.
    command_delay_s : float
        How long after it is issued a velocity command is flown (the command path:
        the simulator's 50 ms), for the prediction.
    view_margin : (float, float)
        Visibility guard of the servoing phase, in normalised image units:
        the IBVS descent (vz < 0) is scaled down linearly from 1 when the
        features are ``view_margin[1]`` or more inside the image border to 0
        when they are ``view_margin[0]`` from it. Descending shrinks the field
        of view on the ground, so an off-centre pad (e.g. one that moves) would
        otherwise leave the image before the lateral error has closed.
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
    settle_timeout_s: float = 5.0
    settle_dwell_s: float = 0.2
    land_brake_s: float = 0.5
    land_offset_m: float = 0.02
    land_yaw_deg: float = 1.0
    search_hold_s: float = 1.0
    search_follow_s: float = 2.0
    search_climb_mps: float = 0.2
    search_max_altitude_m: float = 6.0
    abort_climb_mps: float = 0.4
    abort_climb_s: float = 2.0
    altitude_timeout_s: float = 1.0
    compensate_delay: bool = False
    max_feature_age_s: float = 0.5
    command_delay_s: float = 0.05
    view_margin: tuple[float, float] = (0.05, 0.15)

    def __post_init__(self) -> None:
        if not self.land_error > 0:
            raise ValueError("need land_error > 0")
        if min(self.descent_offset_m, self.land_offset_m, self.land_yaw_deg,
               self.settle_slowdown_m, self.settle_dwell_s) <= 0:
            raise ValueError("descent_offset_m, land_offset_m, land_yaw_deg, settle_slowdown_m "
                             "and settle_dwell_s must be > 0")
        if not 0 < self.land_altitude_m < self.blind_altitude_m:
            raise ValueError("need 0 < land_altitude_m < blind_altitude_m")
        positive = (self.dwell_s, self.error_filter_s, self.descent_speed_mps,
                    self.blind_timeout_s, self.search_climb_mps, self.abort_climb_mps,
                    self.altitude_timeout_s)  # fmt: skip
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
    phase : str
        One of ``PHASES``.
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

    phase: str
    v_body: NDArray[np.float64]
    land: bool = False
    error_norm: float = float("nan")
    gain: float = float("nan")
    reason: str = ""
    metric: str = ERROR_METRIC


_ZERO = np.zeros(4)


@dataclass
class _Memory:
    phase: str = "searching"
    since_ns: int | None = None  # stamp the phase started at
    dwell_since_ns: int | None = None
    filtered_error: float | None = None
    filtered_ns: int | None = None
    settle_since_ns: int | None = None
    settled: bool = False
    blind_since_ns: int | None = None
    follow_v: NDArray[np.float64] | None = None  # a lost moving pad's velocity (body x, y)
    follow_since_ns: int | None = None
    reference: Reference | None = None  # the symmetric variant chosen for this track
    altitude_m: float | None = None
    altitude_ns: int | None = None
    features_ns: int | None = None  # capture stamp of the newest features stepped on
    events: list[str] = field(default_factory=list)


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
    ) -> None:
        self.reference = reference
        lo = camera.normalise([0.0, 0.0])
        hi = camera.normalise([camera.width_px - 1.0, camera.height_px - 1.0])
        self._image_bounds_xy = (lo, hi)
        self.params = params or LandingParams()
        self.servo = IbvsController(ibvs)
        self._m = _Memory()
        self._commands = CommandHistory()

    @property
    def phase(self) -> str:
        return self._m.phase

    def on_altitude(self, stamp_ns: int, z_m: float) -> None:
        """An altitude reading (metres above the pad plane)."""
        if not (np.isfinite(z_m) and z_m >= 0):
            raise ValueError(f"z_m must be a finite height >= 0, got {z_m!r}")
        self._m.altitude_m, self._m.altitude_ns = float(z_m), int(stamp_ns)

    def step(self, stamp_ns: int, points_xy: ArrayLike | None, *,
             now_ns: int | None = None) -> Decision:
        """One track message: the 12 normalised features (label order) or ``None``.

        ``stamp_ns`` is the frame's capture time; ``now_ns`` (message time, at or after
        it) the time of this step, when its command goes out. Given, and with
        ``compensate_delay``, the features are predicted forward over ``now - stamp``.
        """
        m = self._m
        stamp_ns = int(stamp_ns)
        now = stamp_ns if now_ns is None else max(int(now_ns), stamp_ns)
        if m.since_ns is None:
            m.since_ns = stamp_ns
        if m.phase == "landed":
            return Decision("landed", _ZERO.copy(), reason="land issued")
        pts = None if points_xy is None else np.asarray(points_xy, dtype=np.float64)
        if pts is not None and pts.shape != self.reference.xy.shape:
            raise ValueError(
                f"points_xy must have shape {self.reference.xy.shape}, got {pts.shape}"
            )
        z = self._altitude(stamp_ns)
        if z is None:
            return self._sent(now, Decision(m.phase, _ZERO.copy(),
                                            reason="no fresh altitude: holding"))
        if pts is None:
            m.features_ns = None
            return self._sent(now, self._without_track(stamp_ns, z))
        m.features_ns = stamp_ns
        if not self.params.compensate_delay or now_ns is None:
            return self._sent(now, self._with_track(stamp_ns, pts, z))
        age_s = (now - stamp_ns) * 1e-9
        if age_s > self.params.max_feature_age_s and m.phase in ("servoing", "landing"):
            return self._sent(now, self._hold(age_s))
        if m.phase in ("servoing", "landing"):  # a first view has no command to predict with
            pts, z = self._predict(pts, z, stamp_ns, now)
        return self._sent(now, self._with_track(now, pts, z))

    def idle(self, now_ns: int) -> Decision | None:
        """No new frame by ``now_ns``: a hold once the newest features are too old, else None.

        With ``compensate_delay`` off, always None (the last command goes on being flown).
        """
        m, p = self._m, self.params
        if (not p.compensate_delay or m.features_ns is None
                or m.phase not in ("servoing", "landing")):
            return None
        age_s = (int(now_ns) - m.features_ns) * 1e-9
        if age_s <= p.max_feature_age_s:
            return None
        return self._sent(int(now_ns), self._hold(age_s))

    def _hold(self, age_s: float) -> Decision:
        """Stop relative to the pad: fly its estimated velocity, no descent."""
        ff = self._pad_velocity_body()
        v = np.array([ff[0], ff[1], 0.0, ff[3]])
        return Decision(self._m.phase, v, reason=f"features {age_s:.2f} s old: holding")

    def _predict(self, pts: NDArray[np.float64], z: float, stamp_ns: int,
                 now_ns: int) -> tuple[NDArray[np.float64], float]:
        # The drone flew the commands sent since the capture; the pad its estimated velocity.
        mount = self.servo.params.mount
        pad_cam = self.servo.integral_twist
        delay_ns = int(self.params.command_delay_s * 1e9)
        segments = [(dt, mount.twist_to_camera(v) - pad_cam)
                    for dt, v in self._commands.segments(stamp_ns, now_ns, delay_ns)]
        xy, z_pred = predict_features(pts, max(z, 1e-3), segments)
        return xy, z_pred

    def _sent(self, now_ns: int, decision: Decision) -> Decision:
        """Record the command this decision sends (for the prediction), then return it."""
        self._commands.add(now_ns, decision.v_body)
        return decision

    # -- phases --------------------------------------------------------------------------
    def _enter(self, phase: str, stamp_ns: int) -> None:
        if phase != self._m.phase:
            self._m.events.append(f"{self._m.phase}->{phase}")
        self._m.phase, self._m.since_ns = phase, stamp_ns
        self._m.dwell_since_ns = None
        self._m.filtered_error = None
        self._m.settle_since_ns, self._m.settled = None, False
        if phase != "landing":
            self._m.blind_since_ns = None

    def _with_track(self, stamp_ns: int, pts: NDArray[np.float64], z: float) -> Decision:
        m, p = self._m, self.params
        if m.phase in ("searching", "aborted") or m.reference is None:
            self.servo.reset()
            m.follow_v = None
            m.reference = self.reference.nearest(pts)
            self._enter("servoing", stamp_ns)
        ref = m.reference
        m.blind_since_ns = None
        if m.phase == "servoing":
            out = self.servo.step(pts, max(z, 1e-3), ref.xy, ref.z_m, stamp_ns)
            v = out.v_body.copy()
            if v[2] < 0:
                v[2] *= self._descent_scale(pts)
            if self._filter_error(stamp_ns, out.error_norm) < p.land_error:
                if m.dwell_since_ns is None:
                    m.dwell_since_ns = stamp_ns
                if (stamp_ns - m.dwell_since_ns) * 1e-9 >= p.dwell_s:
                    self._enter("landing", stamp_ns)
                    return Decision("landing", v, error_norm=out.error_norm,
                                    gain=out.gain, reason="error below threshold: descending")
            else:
                m.dwell_since_ns = None
            return Decision("servoing", v, error_norm=out.error_norm, gain=out.gain,
                            reason="servoing")
        # landing: descend under the servo, reference rescaled to the current depth.
        # The gate and the settling read the servo's lateral pose error (metres), not
        # ‖e‖: a noisy altitude rescales s* and adds to ‖e‖ an error that is no offset.
        depth = max(z, 1e-3)
        vz_body = -p.descent_speed_mps if self._offset_m() < p.descent_offset_m else 0.0
        if not m.settled:  # slow down into the settle height: stop there, not 10 cm below
            above_m = z - p.settle_altitude_m
            vz_body *= float(np.clip(above_m / p.settle_slowdown_m, 0.25, 1.0))
        if z <= p.settle_altitude_m:
            if self._settle(stamp_ns):
                self._enter("landed", stamp_ns)
                return Decision("landed", _ZERO.copy(), land=True,
                                reason="settled over a still pad: land issued")
            if not m.settled:
                vz_body = 0.0  # last look before the blind part: settle first
        out = self.servo.step(pts, depth, ref.at_depth(depth), depth, stamp_ns,
                              vz_camera=-vz_body)
        return self._maybe_land(stamp_ns, z, out.v_body, out.error_norm, out.gain,
                                "final approach")

    def _without_track(self, stamp_ns: int, z: float) -> Decision:
        m, p = self._m, self.params
        if m.phase == "servoing":
            self._lose_track()
            self._enter("searching", stamp_ns)
        elif m.phase == "landing":
            # Over a still pad, landing blind needs the last look to have been on target (or
            # the settle to be over): a track lost on the way to it is retried, not landed.
            still = self._pad_still()
            if z <= p.blind_altitude_m and not (still and not (m.settled or self._on_target())):
                if m.blind_since_ns is None:
                    m.blind_since_ns = stamp_ns
                if (stamp_ns - m.blind_since_ns) * 1e-9 <= p.blind_timeout_s:
                    ff = self._pad_velocity_body()
                    if still:
                        self._enter("landed", stamp_ns)
                        return Decision("landed", _ZERO.copy(), land=True,
                                        reason="blind over a still pad: land issued")
                    v = np.array([ff[0], ff[1], -p.descent_speed_mps, ff[3]])
                    return self._maybe_land(stamp_ns, z, v, float("nan"), float("nan"),
                                            "blind final descent")
            self._lose_track()
            self._enter("aborted", stamp_ns)
        since_ns = stamp_ns if m.since_ns is None else m.since_ns
        elapsed_s = (stamp_ns - since_ns) * 1e-9
        follow = self._follow(stamp_ns)
        if m.phase == "aborted":
            if elapsed_s < p.abort_climb_s:
                v = np.array([follow[0], follow[1], p.abort_climb_mps, 0.0])
                return Decision("aborted", v, reason="track lost in final approach: climbing back")
            self._enter("searching", stamp_ns)
            elapsed_s = 0.0
        how = " after the pad" if follow.any() else ""
        if elapsed_s < p.search_hold_s or z >= p.search_max_altitude_m:
            v = np.array([follow[0], follow[1], 0.0, 0.0])
            return Decision("searching", v, reason=f"no track: holding{how}")
        return Decision("searching", np.array([follow[0], follow[1], p.search_climb_mps, 0.0]),
                        reason=f"no track: climbing to widen the view{how}")

    def _lose_track(self) -> None:
        """Forget the servo state; keep a moving pad's velocity to follow while searching."""
        m = self._m
        m.follow_v = None if self._pad_still() else self._pad_velocity_body()[:2].copy()
        m.follow_since_ns = None
        self.servo.reset()
        m.reference = None

    def _follow(self, stamp_ns: int) -> NDArray[np.float64]:
        """The pad velocity to fly while searching (zero over a still pad or once stale)."""
        m = self._m
        if m.follow_v is None:
            return np.zeros(2)
        if m.follow_since_ns is None:
            m.follow_since_ns = stamp_ns
        if (stamp_ns - m.follow_since_ns) * 1e-9 > self.params.search_follow_s:
            m.follow_v = None
            return np.zeros(2)
        return m.follow_v

    def _maybe_land(self, stamp_ns: int, z: float, v: NDArray[np.float64], err: float,
                    gain: float, reason: str) -> Decision:
        if z <= self.params.land_altitude_m:
            self._enter("landed", stamp_ns)
            return Decision("landed", _ZERO.copy(), land=True, error_norm=err, gain=gain,
                            reason="land altitude reached: land issued")
        return Decision("landing", v, error_norm=err, gain=gain, reason=reason)

    def _settle(self, stamp_ns: int) -> bool:
        """At the settle height: whether to land now; else updates ``settled`` (go on down)."""
        m, p = self._m, self.params
        if m.settle_since_ns is None:
            m.settle_since_ns = stamp_ns
        on_target = self._on_target()
        if m.settled:  # timed out, or settled over a moving pad: descending
            return on_target and self._pad_still()
        if not on_target:
            m.dwell_since_ns = None
        elif m.dwell_since_ns is None:
            m.dwell_since_ns = stamp_ns
        held = m.dwell_since_ns is not None and (
            (stamp_ns - m.dwell_since_ns) * 1e-9 >= p.settle_dwell_s)
        if held and self._pad_still():
            return True
        timed_out = (stamp_ns - m.settle_since_ns) * 1e-9 >= p.settle_timeout_s
        m.settled = held or timed_out
        return False

    def _offset_m(self) -> float:
        """Lateral distance to the goal at the last servo step, metres."""
        return float(np.hypot(*self.servo.pose_error[:2]))

    def _on_target(self) -> bool:
        # The drone's own land manoeuvre brakes its ground speed with a time constant of
        # about land_brake_s: it comes down near offset + land_brake_s * relative speed.
        pose, rate = self.servo.pose_error, self.servo.pose_error_rate
        predicted = pose[:2] + self.params.land_brake_s * rate[:2]
        return (float(np.hypot(*predicted)) < self.params.land_offset_m
                and abs(float(pose[3])) < np.radians(self.params.land_yaw_deg))

    def _pad_velocity_body(self) -> NDArray[np.float64]:
        """The integral term in the body frame: the estimated pad velocity (vx, vy, vz, ωz)."""
        return self.servo.params.mount.twist_to_body(self.servo.integral_twist)

    def _pad_still(self) -> bool:
        ff = self._pad_velocity_body()
        return float(np.hypot(ff[0], ff[1])) < self.params.blind_min_speed_mps

    def _filter_error(self, stamp_ns: int, error: float) -> float:
        m = self._m
        if m.filtered_error is None or m.filtered_ns is None:
            m.filtered_error = error
        else:
            dt_s = max((stamp_ns - m.filtered_ns) * 1e-9, 0.0)
            a = float(np.exp(-dt_s / self.params.error_filter_s))
            m.filtered_error = a * m.filtered_error + (1 - a) * error
        m.filtered_ns = stamp_ns
        return m.filtered_error

    def _descent_scale(self, pts: NDArray[np.float64]) -> float:
        lo, hi = self._image_bounds_xy
        margin = float(min(np.min(pts - lo), np.min(hi - pts)))
        m0, m1 = self.params.view_margin
        return float(np.clip((margin - m0) / (m1 - m0), 0.0, 1.0))

    def _altitude(self, stamp_ns: int) -> float | None:
        m = self._m
        if m.altitude_m is None or m.altitude_ns is None:
            return None
        if (stamp_ns - m.altitude_ns) * 1e-9 > self.params.altitude_timeout_s:
            return None
        return m.altitude_m

    @property
    def events(self) -> list[str]:
        """Phase transitions so far, ``"from->to"`` (for tests and logs)."""
        return list(self._m.events)
