"""The pad's velocity, estimated by the landing logic from what it sees and what it flew.

Each look gives the pad centre relative to the camera in metres (the centroid of the
12 corners times the altitude) and the camera's yaw from the asked heading (the turn of
the corners against ``s*``). Between two looks the camera moved by what the drone was
commanded to fly (``helipad.delay.CommandHistory``), through a first-order lag
(``OwnMotion``). A constant-velocity Kalman filter in the goal's axes (fixed to the
pad, which does not turn) then holds the pad's position and velocity; looks that do
not fit are gated out, and a run of them restarts the filter. Pure: time comes in as
``stamp_ns`` arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.delay import CommandHistory

#: A body twist ``(vx, vy, vz, ωz)`` to the camera twist it gives (the robot's frame change).
ToCamera = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class PadFilterParams:
    """Noise levels, gate and lag of the pad-velocity filter (chosen in docs/servo.md).

    Attributes
    ----------
    accel_noise_mps2 : float
        Square root of the spectral density of the pad's acceleration (white noise): how
        fast its velocity may wander, m/s per √s. It also absorbs what the lag model
        misses of the drone's own motion.
    own_motion_noise : float
        How far the drone's true path wanders from the one its commands predict (its
        velocity loop on a noisy 5 Hz speed report): a random walk of the offset, m/√s.
        Against it the velocity is an average over a few seconds, not one frame.
    position_noise : float
        Noise of a corner centroid, normalised image units (times the altitude: metres).
    altitude_noise_m : float
        Noise of the altitude, which scales the measured offset.
    initial_speed_mps : float
        Standard deviation of the pad's speed before it has been seen moving.
    gate : float
        A look whose normalised innovation squared (2 degrees of freedom) exceeds this
        is an outlier and is not used.
    max_outliers : int
        That many outliers in a row mean the track jumped: the filter restarts on the
        newest look.
    max_gap_s : float
        Looks further apart than this restart the position (the velocity is kept).
    drone_lag_s : float
        Time constant with which the drone's velocity follows its command (its velocity
        loop, closed on a 5 Hz speed report).
    transient_noise : float
        The lag model's error, as a fraction of how far it puts the drone from its
        commands over an interval (``OwnMotion.transient_m``): a hard manoeuvre is
        flown less as modelled than a steady flight (the real velocity loop overshoots
        and lags more than one first-order lag), and the filter must not read that
        error as the pad's velocity.
    feed_forward_min_speed_mps : float
        The landing adds the estimate to the servo's command only above this speed: in
        gusts a still pad's estimate wanders by up to about 0.1 m/s.
    """

    accel_noise_mps2: float = 0.01
    own_motion_noise: float = 0.05
    position_noise: float = 0.003
    altitude_noise_m: float = 0.05
    initial_speed_mps: float = 0.5
    gate: float = 16.0
    max_outliers: int = 5
    max_gap_s: float = 1.0
    drone_lag_s: float = 0.15
    transient_noise: float = 1.0
    feed_forward_min_speed_mps: float = 0.15

    def __post_init__(self) -> None:
        positive = (
            self.accel_noise_mps2,
            self.own_motion_noise,
            self.position_noise,
            self.initial_speed_mps,
            self.gate,
            self.max_gap_s,
            self.drone_lag_s,
        )
        non_negative = (
            self.altitude_noise_m,
            self.transient_noise,
            self.feed_forward_min_speed_mps,
        )
        if min(positive) <= 0 or min(non_negative) < 0:
            raise ValueError(
                "accel_noise_mps2, own_motion_noise, position_noise, initial_speed_mps, gate, "
                "max_gap_s and drone_lag_s must be > 0, altitude_noise_m, transient_noise and "
                "feed_forward_min_speed_mps >= 0"
            )
        if self.max_outliers < 1:
            raise ValueError(f"max_outliers must be >= 1, got {self.max_outliers!r}")


def _rot(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class PadLook:
    """One look at the pad.

    Attributes
    ----------
    offset_m : (2,) ndarray
        The pad centre relative to the camera, camera axes (X right, Y down), metres.
    yaw_rad : float
        The camera's yaw from the goal heading (about its optical axis, X towards Y).
    sigma_m : float
        Standard deviation of ``offset_m`` per axis.
    """

    offset_m: NDArray[np.float64]
    yaw_rad: float
    sigma_m: float


def look_at_pad(
    points_xy: ArrayLike, z_m: float, reference_xy: ArrayLike, params: PadFilterParams
) -> PadLook:
    """The pad seen in ``points_xy`` (12 corners, label order) from ``z_m`` up.

    The corners are symmetric about the pad centre, so their centroid is the centre's
    image; the yaw is the least-squares turn of the centred corners onto the centred
    ``reference_xy`` (the same labels).
    """
    xy = np.asarray(points_xy, dtype=np.float64)
    ref = np.asarray(reference_xy, dtype=np.float64)
    if xy.shape != ref.shape or xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"points_xy {xy.shape} and reference_xy {ref.shape} must be (N, 2)")
    centre = xy.mean(axis=0)
    a, b = ref - ref.mean(axis=0), xy - centre
    # The view turns against the camera: b ≈ R(-yaw) a.
    turn = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    sigma = float(
        np.hypot(params.position_noise * z_m, params.altitude_noise_m * np.hypot(*centre))
    )
    return PadLook(offset_m=z_m * centre, yaw_rad=-turn, sigma_m=sigma)


class OwnMotion:
    """The camera's displacement between two stamps, from the commands the drone was sent.

    The drone's body velocity follows each command, ``command_delay_s`` after it was
    issued, with a first-order lag ``lag_s``; the displacement is taken in the camera's
    axes at the start of the interval (the turn within one frame is ignored).
    """

    def __init__(self, lag_s: float, command_delay_s: float, to_camera: ToCamera) -> None:
        if not (lag_s > 0 and command_delay_s >= 0):
            raise ValueError(
                f"need lag_s > 0 and command_delay_s >= 0, got {lag_s}, {command_delay_s}"
            )
        self._lag_s, self._delay_ns = lag_s, int(command_delay_s * 1e9)
        self._to_camera = to_camera
        self._velocity_b = np.zeros(4)
        self._stamp_ns: int | None = None
        #: Horizontal distance, over the last ``advance``, between the commands and the
        #: lagged velocity flown: how far the drone was from a steady flight (m).
        self.transient_m = 0.0

    def advance(self, commands: CommandHistory, stamp_ns: int) -> NDArray[np.float64]:
        """The camera's displacement ``(X, Y, Z, yaw)`` since the last call (zero on the first)."""
        stamp_ns = int(stamp_ns)
        last, self._stamp_ns = self._stamp_ns, stamp_ns
        self.transient_m = 0.0  # no interval flown yet: nothing from the last one stays
        if last is None or stamp_ns <= last:
            if last is not None and stamp_ns < last:
                self._stamp_ns = last
            return np.zeros(4)
        tau = self._lag_s
        moved_b = np.zeros(4)
        v = self._velocity_b
        transient = 0.0
        for dt_s, command in commands.segments(last, stamp_ns, self._delay_ns):
            decay = float(np.exp(-dt_s / tau))
            lagged = (v - command) * tau * (1.0 - decay)
            moved_b += command * dt_s + lagged
            transient += float(np.hypot(lagged[0], lagged[1]))
            v = command + (v - command) * decay
        self._velocity_b = v
        self.transient_m = transient
        return self._to_camera(moved_b)


class PadVelocityFilter:
    """Constant-velocity Kalman filter on the pad's offset from the camera, goal axes.

    State per horizontal axis: the offset ``p`` (m) and the pad's velocity ``v`` (m/s);
    ``p`` moves by ``v·dt`` less the camera's own displacement. Both axes share one
    covariance (the noise is isotropic). ``reset()`` forgets everything.
    """

    def __init__(self, params: PadFilterParams | None = None) -> None:
        self.params = params or PadFilterParams()
        self.reset()

    def reset(self) -> None:
        self._p: NDArray[np.float64] | None = None  # offset, goal axes
        self._v = np.zeros(2)  # pad velocity, goal axes
        self._cov = np.zeros((2, 2))  # [[pp, pv], [pv, vv]], per axis
        self._stamp_ns = 0
        self._yaw_rad = 0.0
        self._outliers = 0

    @property
    def ready(self) -> bool:
        """Whether the filter has a track (a velocity, if a rough one at first)."""
        return self._p is not None

    @property
    def speed_sigma_mps(self) -> float:
        """Standard deviation of each velocity component (the initial one before a look)."""
        return float(np.sqrt(self._cov[1, 1])) if self.ready else self.params.initial_speed_mps

    def velocity_camera(self) -> NDArray[np.float64]:
        """The pad's velocity in the camera's axes at the last look ``(vX, vY)`` (zero before)."""
        return _rot(-self._yaw_rad) @ self._v

    def offset_camera(self) -> NDArray[np.float64]:
        """The pad centre relative to the camera, camera axes (m), as last updated or coasted."""
        return np.zeros(2) if self._p is None else _rot(-self._yaw_rad) @ self._p

    def to_camera(self, goal_xy: ArrayLike) -> NDArray[np.float64]:
        """A vector in the goal's axes, in the camera's axes at the last look."""
        return _rot(-self._yaw_rad) @ np.asarray(goal_xy, dtype=np.float64)

    def coast(self, stamp_ns: int, moved_camera: ArrayLike, transient_m: float = 0.0) -> None:
        """No look: carry the offset forward by the pad's velocity and the camera's motion."""
        if self._p is None:
            return
        dt_s = (int(stamp_ns) - self._stamp_ns) * 1e-9
        if dt_s <= 0:
            return
        self._p, self._cov = self._predict(dt_s, moved_camera, transient_m)
        self._stamp_ns = int(stamp_ns)

    def update(
        self, stamp_ns: int, look: PadLook, moved_camera: ArrayLike, transient_m: float = 0.0
    ) -> bool:
        """Take one look, ``moved_camera`` (camera axes of the previous look) since the last.

        ``transient_m`` is ``OwnMotion.transient_m`` of that displacement. Returns
        whether the look was used (False: gated out as an outlier).
        """
        stamp_ns = int(stamp_ns)
        z = _rot(look.yaw_rad) @ look.offset_m
        r = look.sigma_m**2
        p = self.params
        dt_s = (stamp_ns - self._stamp_ns) * 1e-9
        if self._p is None or dt_s > p.max_gap_s or dt_s < 0:
            self._start(stamp_ns, z, r, look.yaw_rad, keep_velocity=self._p is not None)
            return True
        pred, cov = self._predict(dt_s, moved_camera, transient_m)
        s = cov[0, 0] + r
        innovation = z - pred
        self._stamp_ns, self._yaw_rad = stamp_ns, look.yaw_rad
        if float(innovation @ innovation) / s > p.gate:
            self._outliers += 1
            if self._outliers >= p.max_outliers:
                self._start(stamp_ns, z, r, look.yaw_rad, keep_velocity=False)
                return True
            self._p, self._cov = pred, cov  # coast on the prediction
            return False
        self._outliers = 0
        gain = cov[:, 0] / s
        self._p = pred + gain[0] * innovation
        self._v = self._v + gain[1] * innovation
        self._cov = cov - np.outer(gain, cov[0, :])
        return True

    def _predict(
        self, dt_s: float, moved_camera: ArrayLike, transient_m: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        assert self._p is not None
        p = self.params
        moved_g = _rot(self._yaw_rad) @ np.asarray(moved_camera, dtype=np.float64)[:2]
        pred = self._p + self._v * dt_s - moved_g
        q = p.accel_noise_mps2**2
        f = np.array([[1.0, dt_s], [0.0, 1.0]])
        cov = f @ self._cov @ f.T + q * np.array([[dt_s**3 / 3, dt_s**2 / 2], [dt_s**2 / 2, dt_s]])
        cov[0, 0] += p.own_motion_noise**2 * dt_s + (p.transient_noise * transient_m) ** 2
        return pred, cov

    def _start(
        self,
        stamp_ns: int,
        z: NDArray[np.float64],
        r: float,
        yaw_rad: float,
        *,
        keep_velocity: bool,
    ) -> None:
        if not keep_velocity:
            self._v = np.zeros(2)
        q = self.params.accel_noise_mps2**2
        gap_s = max((stamp_ns - self._stamp_ns) * 1e-9, 0.0)
        vv = self._cov[1, 1] + q * gap_s if keep_velocity else self.params.initial_speed_mps**2
        self._p = z.copy()
        self._cov = np.array([[r, 0.0], [0.0, max(vv, 1e-6)]])
        self._stamp_ns, self._yaw_rad, self._outliers = stamp_ns, yaw_rad, 0
