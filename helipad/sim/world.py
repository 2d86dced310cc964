"""The simulated world: a drone, wind gusts, a pad that can move, and ground truth.

The camera is a stabilised nadir camera (the Bebop 2 stabilises its stream
digitally): its pose is the drone's position and yaw moved by the mount (by
default the Bebop 2's, ``helipad.ibvs.BEBOP2_MOUNT``: in the nose) and has no
roll or pitch. Ground truth gives both the camera's pose and the drone's
centre, which is what lands. Time is the simulation's, advanced by ``advance(dt_s)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from helipad.geometry import CameraPose, PadPose, rot_z, wrap_angle
from helipad.ibvs import BEBOP2_MOUNT, CameraMount
from helipad.sim.dynamics import Drone, DroneParams, DroneState


@dataclass(frozen=True)
class PadMotion:
    """A pad gliding at constant velocity (and optionally turning).

    Attributes
    ----------
    start : PadPose
        Pose at time 0.
    velocity_mps : tuple of 2 floats
        World-frame velocity.
    yaw_rate_radps : float
        Turn rate (CCW positive).
    """

    start: PadPose = field(default_factory=PadPose)
    velocity_mps: tuple[float, float] = (0.0, 0.0)
    yaw_rate_radps: float = 0.0

    def pose_at(self, t_s: float) -> PadPose:
        return PadPose(
            self.start.x_m + self.velocity_mps[0] * t_s,
            self.start.y_m + self.velocity_mps[1] * t_s,
            wrap_angle(self.start.yaw_rad + self.yaw_rate_radps * t_s),
        )


@dataclass(frozen=True)
class WindParams:
    """Horizontal wind: a steady part plus Gauss-Markov gusts, capped in speed.

    Attributes
    ----------
    mean_mps : tuple of 2 floats
        Steady wind, world frame.
    gust_sigma_mps : float
        Stationary standard deviation of each gust component.
    gust_tau_s : float
        Correlation time of the gusts.
    max_speed_mps : float
        Cap on the total wind speed ("gusts up to 2 m/s").
    """

    mean_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.0
    gust_tau_s: float = 3.0
    max_speed_mps: float = 0.0

    def __post_init__(self) -> None:
        if self.gust_sigma_mps < 0 or self.gust_tau_s <= 0 or self.max_speed_mps < 0:
            raise ValueError("gust_sigma_mps >= 0, gust_tau_s > 0 and max_speed_mps >= 0 needed")


class Wind:
    """The wind process, deterministic for its generator."""

    def __init__(self, params: WindParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._gust = rng.normal(0.0, params.gust_sigma_mps, size=2)

    def advance(self, dt_s: float) -> NDArray[np.float64]:
        """Step the gusts by ``dt_s`` and return the wind ``(2,)`` m/s."""
        p = self.params
        if p.gust_sigma_mps > 0:
            a = float(np.exp(-dt_s / p.gust_tau_s))
            self._gust = a * self._gust + p.gust_sigma_mps * np.sqrt(1 - a * a) * self._rng.normal(
                size=2
            )
        return self.current()

    def current(self) -> NDArray[np.float64]:
        w = np.asarray(self.params.mean_mps, dtype=np.float64) + self._gust
        speed = float(np.hypot(*w))
        cap = self.params.max_speed_mps
        if speed > cap:
            w = w * (cap / speed) if speed > 0 else w
        return w


@dataclass(frozen=True)
class Truth:
    """Ground truth at one instant (world frame).

    ``camera`` is the camera's pose (what is rendered), ``drone`` the drone's centre and
    heading (what lands: touchdown errors are measured there).
    """

    t_s: float
    camera: CameraPose
    pad: PadPose
    drone_velocity_mps: NDArray[np.float64]
    wind_mps: NDArray[np.float64]
    flying_state: str
    drone: CameraPose


def drone_pose_for_camera(camera: CameraPose, mount: CameraMount) -> CameraPose:
    """The drone's centre and heading that put its camera (on ``mount``) at ``camera``."""
    yaw = wrap_angle(camera.yaw_rad - mount.yaw_rad)
    p = camera.position - rot_z(yaw) @ np.asarray(mount.offset_m, dtype=np.float64)
    return CameraPose(float(p[0]), float(p[1]), float(p[2]), yaw)


class World:
    """Drone + wind + pad, advanced together."""

    def __init__(
        self,
        drone_state: DroneState,
        pad_motion: PadMotion,
        wind: WindParams,
        rng: np.random.Generator,
        *,
        drone_params: DroneParams | None = None,
        mount: CameraMount | None = None,
    ) -> None:
        self.drone = Drone(drone_state, drone_params)
        self.pad_motion = pad_motion
        self.wind = Wind(wind, rng)
        self.mount = BEBOP2_MOUNT if mount is None else mount
        self.t_s = 0.0

    def advance(self, dt_s: float) -> None:
        wind = self.wind.advance(dt_s)
        self.drone.step(dt_s, wind)
        self.t_s += dt_s

    def pad_pose(self) -> PadPose:
        return self.pad_motion.pose_at(self.t_s)

    def camera_pose(self) -> CameraPose:
        st = self.drone.state
        offset_w = rot_z(st.yaw_rad) @ np.asarray(self.mount.offset_m, dtype=np.float64)
        p = st.position_m + offset_w
        return CameraPose(
            float(p[0]), float(p[1]), float(p[2]), wrap_angle(st.yaw_rad + self.mount.yaw_rad)
        )

    def drone_pose(self) -> CameraPose:
        """The drone's centre and heading (no roll or pitch: only position and yaw count)."""
        st = self.drone.state
        p = st.position_m
        return CameraPose(float(p[0]), float(p[1]), float(p[2]), wrap_angle(st.yaw_rad))

    def truth(self) -> Truth:
        st = self.drone.state
        return Truth(
            self.t_s,
            self.camera_pose(),
            self.pad_pose(),
            st.velocity_mps.copy(),
            self.wind.current(),
            st.flying_state,
            self.drone_pose(),
        )
