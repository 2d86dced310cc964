"""The vehicle behind the fake Bebop: the project's simulator, seen as ARSDK sees it.

``helipad.sim.world.World`` flies the PCMDs (Bebop PCMD semantics) and
``helipad.render`` draws the nadir camera. This module only translates:
commands in (TakeOff, Landing, Emergency, PCMD, settings), ARSDK telemetry
out, in the drone's own conventions:

* ``AltitudeChanged``: metres above the take-off point, i.e. the camera
  height above the ground minus the height it stands at when landed (0 on
  the ground, as the real drone reports).
* ``AttitudeChanged``: aerospace angles, roll + right side down, pitch +
  nose up, yaw + clockwise from north (the simulator's FLU yaw negated, its
  nose-down pitch negated).
* ``SpeedChanged``: NED, north = world x, east = -world y, down = -world z.

Emergency (motors cut) is the one state the simulator does not model: the
drone drops to the ground, reports ``emergency`` for ``emergency_hold_s``,
then ``landed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import PadPose
from helipad.pad import DEFAULT_PAD_SPEC, PadSpec
from helipad.pcmd import Pcmd, PcmdLimits
from helipad.render import RenderConditions, make_background, render_view
from helipad.sim.dynamics import DroneState
from helipad.sim.world import PadMotion, WindParams, World
from services.bebop_bridge.arsdk.commands import FlyingState

_STATES = {
    "landed": FlyingState.LANDED,
    "takingoff": FlyingState.TAKINGOFF,
    "hovering": FlyingState.HOVERING,
    "flying": FlyingState.FLYING,
    "landing": FlyingState.LANDING,
}


@dataclass(frozen=True)
class Scene:
    """Where the fake drone and the pad are, and what the ground looks like.

    Attributes
    ----------
    start_xy_m, start_yaw_rad : drone start on the ground (world frame).
    pad : PadPose
        The pad on the ground.
    background : str or None
        ``make_background`` kind, None for a random one, ``"flat"`` for none.
    clutter : bool
        Distractors on the ground.
    seed : int
        Seeds the background, wind and camera noise.
    wind : WindParams
        Wind (none by default).
    """

    start_xy_m: tuple[float, float] = (0.3, -0.2)
    start_yaw_rad: float = 0.2
    pad: PadPose = field(default_factory=PadPose)
    pad_spec: PadSpec = DEFAULT_PAD_SPEC
    background: str | None = None
    clutter: bool = True
    seed: int = 0
    wind: WindParams = field(default_factory=WindParams)


@dataclass(frozen=True)
class Telemetry:
    """One snapshot in ARSDK units and conventions (see module docstring)."""

    flying_state: FlyingState
    altitude_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    north_mps: float
    east_mps: float
    down_mps: float
    battery_percent: int


class SimulatedBebop:
    """The simulator driven by ARSDK commands. Not thread-safe: the server locks it."""

    def __init__(
        self,
        scene: Scene | None = None,
        camera: CameraIntrinsics = BEBOP2,
        *,
        render: bool = True,
        emergency_hold_s: float = 1.0,
        battery_drain_per_s: float = 1.0 / 15.0,
    ) -> None:
        self.scene = scene or Scene()
        self.camera = camera
        self._rng = np.random.default_rng(self.scene.seed)
        gear = 0.05
        state = DroneState(
            position_m=np.array([*self.scene.start_xy_m, gear]),
            yaw_rad=self.scene.start_yaw_rad,
            flying_state="landed",
        )
        self.world = World(state, PadMotion(self.scene.pad), self.scene.wind, self._rng)
        self._gear_m = self.world.drone.params.gear_height_m
        self.world.drone.state.position_m[2] = self._gear_m
        self._render = render
        self._background = None
        if render and self.scene.background != "flat":
            pad = self.scene.pad
            clear = ((pad.x_m, pad.y_m, 1.5 * self.scene.pad_spec.ring_outer_radius_m),)
            self._background = make_background(
                camera,
                np.random.default_rng(self.scene.seed + 1),
                kind=self.scene.background,
                clutter=self.scene.clutter,
                center_xy_m=(pad.x_m, pad.y_m),
                keep_clear=clear,
            )
        self._emergency_left_s = 0.0
        self._emergency_hold_s = emergency_hold_s
        self._battery = 100.0
        self._drain = battery_drain_per_s
        self.pcmd_received = 0

    # --- commands -----------------------------------------------------------------------

    def takeoff(self) -> None:
        if self._emergency_left_s <= 0:
            self.world.drone.takeoff()

    def land(self) -> None:
        self.world.drone.land()

    def emergency(self) -> None:
        """Motors cut: the drone falls where it is."""
        st = self.world.drone.state
        st.position_m[2] = self._gear_m
        st.velocity_mps = np.zeros(3)
        st.roll_rad = st.pitch_rad = st.yaw_rate_radps = 0.0
        st.flying_state = "landed"
        self._emergency_left_s = self._emergency_hold_s

    def pcmd(self, flag: int, roll: int, pitch: int, yaw: int, gaz: int) -> None:
        """A PCMD as received (values already range-checked by the codec)."""
        self.pcmd_received += 1
        clamp = lambda v: max(-100, min(100, int(v)))  # noqa: E731 - the drone clamps too
        self.world.drone.command(
            Pcmd(1 if flag else 0, clamp(roll), clamp(pitch), clamp(yaw), clamp(gaz))
        )

    def hover(self) -> None:
        """What the Bebop does when the controller goes silent."""
        self.world.drone.command(Pcmd(0, 0, 0, 0, 0))

    def set_limits(
        self,
        *,
        max_tilt_deg: float | None = None,
        max_vertical_speed_mps: float | None = None,
        max_rotation_speed_dps: float | None = None,
    ) -> PcmdLimits:
        """Apply piloting settings (clamped to the Bebop 2's ranges); returns the new ones."""
        drone = self.world.drone
        lim = drone.params.limits
        if max_tilt_deg is not None:
            lim = replace(lim, max_tilt_rad=math.radians(min(max(max_tilt_deg, 5.0), 35.0)))
        if max_vertical_speed_mps is not None:
            lim = replace(lim, max_vertical_speed_mps=min(max(max_vertical_speed_mps, 0.5), 6.0))
        if max_rotation_speed_dps is not None:
            rate = min(max(max_rotation_speed_dps, 10.0), 200.0)
            lim = replace(lim, max_yaw_rate_radps=math.radians(rate))
        drone.params = replace(drone.params, limits=lim)
        return lim

    # --- time ---------------------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        if self._emergency_left_s > 0:
            self._emergency_left_s -= dt_s
            return
        self.world.advance(dt_s)
        if self.world.drone.state.flying_state != "landed":
            self._battery = max(0.0, self._battery - self._drain * dt_s)

    @property
    def flying_state(self) -> FlyingState:
        if self._emergency_left_s > 0:
            return FlyingState.EMERGENCY
        return _STATES[self.world.drone.state.flying_state]

    def telemetry(self) -> Telemetry:
        st = self.world.drone.state
        v = st.velocity_mps
        return Telemetry(
            flying_state=self.flying_state,
            altitude_m=max(0.0, float(st.position_m[2]) - self._gear_m),
            roll_rad=float(st.roll_rad),
            pitch_rad=-float(st.pitch_rad),
            yaw_rad=-float(st.yaw_rad),
            north_mps=float(v[0]),
            east_mps=-float(v[1]),
            down_mps=-float(v[2]),
            battery_percent=round(self._battery),
        )

    def limits(self) -> PcmdLimits:
        return self.world.drone.params.limits

    # --- camera -------------------------------------------------------------------------

    def camera_image(self, frame_index: int) -> NDArray[np.uint8]:
        """The nadir camera's current view (mono8), or a test pattern without rendering."""
        if not self._render:
            return test_pattern(self.camera, frame_index)
        result = render_view(
            self.scene.pad_spec,
            self.camera,
            self.world.camera_pose(),
            self.world.pad_pose(),
            self._rng,
            RenderConditions.clean(),
            background=self._background,
        )
        return result.image


def test_pattern(camera: CameraIntrinsics, frame_index: int) -> NDArray[np.uint8]:
    """A cheap moving pattern: a bar that advances 8 px a frame over a gradient."""
    w, h = camera.width_px, camera.height_px
    image = np.empty((h, w), dtype=np.uint8)
    image[:] = (np.arange(w, dtype=np.uint32) * 255 // max(w - 1, 1)).astype(np.uint8)
    x = (frame_index * 8) % w
    image[:, x : x + 24] = 255
    image[h // 3 : h // 3 + 40, : (frame_index % 60) * w // 60] = 0
    return image
