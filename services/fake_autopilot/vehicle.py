"""The vehicle behind the fake autopilot: PX4's commander semantics over the project's simulator.

``helipad.sim.world.World`` flies Bebop-like PCMDs; a velocity-setpoint autopilot model sits
on top: ``helipad.pcmd.VelocityLoop`` (velocity -> attitude, with an integral on the
measured speed error) turns a body-frame velocity setpoint into the PCMD the simulator
flies. Modes, as PX4 has them where they matter here:

* arming (``MAV_CMD_COMPONENT_ARM_DISARM``) only on the ground; a disarm in the air is
  DENIED unless forced (param2 21196: the motors are cut, the drone falls);
* ``MAV_CMD_NAV_TAKEOFF`` (armed, on the ground) -> AUTO.TAKEOFF, climbing to
  ``takeoff_alt_m`` (PX4's MIS_TAKEOFF_ALT), then AUTO.LOITER;
* OFFBOARD (``MAV_CMD_DO_SET_MODE``) only while a velocity setpoint stream is alive
  (a setpoint within ``offboard_loss_s``), else TEMPORARILY_REJECTED, as PX4's commander
  rejects a mode it cannot run; in OFFBOARD, ``offboard_loss_s`` (COM_OF_LOSS_T, 0.5 s
  here) without a setpoint -> the failsafe ``offboard_loss_action`` (hold or land;
  COM_OBL_RC_ACT);
* AUTO.LOITER (hold): PCMD hover (the simulator brakes and holds);
* AUTO.LAND / ``MAV_CMD_NAV_LAND``: the simulator's own landing; with param2 (precision
  land mode) 1 or 2 and a fresh LANDING_TARGET, AUTO.PRECLAND: fly over the target, descend
  while within ``pld_hacc_rad_m`` (PLD_HACC_RAD), the last ``pld_fappr_alt_m`` (PLD_FAPPR_ALT)
  as a normal landing; the target lost for ``pld_btout_s`` (PLD_BTOUT) -> hold over its last
  position, and after ``pld_srch_tout_s`` (PLD_SRCH_TOUT) a normal landing;
* the vehicle disarms ``disarm_land_s`` after touching down (COM_DISARM_LAND).

Frames: local NED, origin at the start point on the ground: north = world x, east =
-world y, down = -(world z - standing height). Yaw NED = -yaw of the simulator (FLU).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.pcmd import HOVER, VelocityLoop
from services.bebop_bridge import mavproto as mp
from services.bebop_bridge.mavproto import mav
from services.fake_bebop.drone import Scene, SimulatedBebop


@dataclass(frozen=True)
class AutopilotParams:
    """The fake's parameters (PX4's names in brackets)."""

    system_id: int = 1
    takeoff_alt_m: float = 2.0  # MIS_TAKEOFF_ALT
    offboard_loss_s: float = 0.5  # COM_OF_LOSS_T
    offboard_loss_action: str = "hold"  # COM_OBL_RC_ACT: hold or land
    pld_hacc_rad_m: float = 0.2  # PLD_HACC_RAD
    pld_fappr_alt_m: float = 0.3  # PLD_FAPPR_ALT
    pld_btout_s: float = 1.0  # PLD_BTOUT
    pld_srch_tout_s: float = 10.0  # PLD_SRCH_TOUT
    precland_speed_mps: float = 0.5  # MPC_XY_P-like horizontal approach speed cap
    land_speed_mps: float = 0.5  # MPC_LAND_SPEED
    disarm_land_s: float = 2.0  # COM_DISARM_LAND
    rangefinder: bool = True

    def __post_init__(self) -> None:
        if self.offboard_loss_action not in ("hold", "land"):
            raise ValueError(
                f"offboard_loss_action: hold or land, got {self.offboard_loss_action!r}"
            )
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"system_id: must be in [1, 255], got {self.system_id}")
        if not 0.5 <= self.takeoff_alt_m <= 20:
            raise ValueError(f"takeoff_alt_m: must be in [0.5, 20], got {self.takeoff_alt_m}")


@dataclass
class Setpoint:
    v_flu: NDArray[np.float64]  # body FLU (vx, vy, vz, yaw_rate)
    t_s: float


@dataclass
class Target:
    ned_m: NDArray[np.float64]
    t_s: float


@dataclass
class Events:
    """What happened in the vehicle that tests and the server's log read."""

    failsafes: list[tuple[float, str]] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)
    setpoints_flown: int = 0


class Px4Vehicle:
    """The simulated vehicle with PX4 mode semantics. Not thread-safe: the server locks it.

    Time comes in as ``now_s`` (the server's monotonic clock) on every call.
    """

    def __init__(
        self,
        scene: Scene | None = None,
        params: AutopilotParams | None = None,
        *,
        camera: CameraIntrinsics = BEBOP2,
        render: bool = True,
    ) -> None:
        self.params = params or AutopilotParams()
        self.sim = SimulatedBebop(scene or Scene(), camera, render=render)
        drone = self.sim.world.drone
        drone.params = replace(
            drone.params,
            takeoff_altitude_m=self.params.takeoff_alt_m,
            land_speed_mps=self.params.land_speed_mps,
        )
        self._gear_m = drone.params.gear_height_m
        self._home = drone.state.position_m[:2].copy()
        self.loop = VelocityLoop()
        self.mode = mp.PX4_HOLD
        self.armed = False
        self.setpoint: Setpoint | None = None
        self.target: Target | None = None
        self.events = Events()
        self._precision = False
        self._target_lost_since: float | None = None
        self._hold_xy: NDArray[np.float64] | None = None
        self._landed_since: float | None = None
        self._was_airborne = False

    # -- what the server reports ------------------------------------------------------

    @property
    def flying_state(self) -> str:
        return self.sim.world.drone.state.flying_state

    @property
    def landed_state(self) -> int:
        fs = self.flying_state
        if fs == "landed":
            return mav.MAV_LANDED_STATE_ON_GROUND
        if fs == "takingoff":
            return mav.MAV_LANDED_STATE_TAKEOFF
        if fs == "landing" or self.mode in (mp.PX4_LAND, mp.PX4_PRECLAND):
            return mav.MAV_LANDED_STATE_LANDING
        return mav.MAV_LANDED_STATE_IN_AIR

    def position_ned(self) -> NDArray[np.float64]:
        p = self.sim.world.drone.state.position_m
        return np.array([p[0] - self._home[0], -(p[1] - self._home[1]), -(p[2] - self._gear_m)])

    def velocity_ned(self) -> NDArray[np.float64]:
        v = self.sim.world.drone.state.velocity_mps
        return np.array([v[0], -v[1], -v[2]])

    def yaw_ned(self) -> float:
        return -float(self.sim.world.drone.state.yaw_rad)

    def height_m(self) -> float:
        """Camera height above the ground (what a downward rangefinder beside it reads)."""
        return float(self.sim.world.drone.state.position_m[2])

    def mode_name(self) -> str:
        return self.mode.name

    # -- commands ---------------------------------------------------------------------

    def command(self, cmd: int, p: tuple[float, ...], now_s: float) -> int:
        """Carry out one COMMAND_LONG; its MAV_RESULT."""
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] > 0.5, force=abs(p[1] - mp.FORCE_DISARM) < 0.5, now_s=now_s)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mav.MAV_RESULT_UNSUPPORTED
            return self._set_mode(mp.Px4Mode(int(p[1]), int(p[2])), now_s)
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or self.flying_state != "landed":
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self.sim.takeoff()
            self._enter(mp.PX4_TAKEOFF, now_s)
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_NAV_LAND:
            if self.flying_state == "landed":
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self._land(precision=int(p[1]) in (1, 2), now_s=now_s)
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            # PX4 refuses to reboot while armed.
            return mav.MAV_RESULT_DENIED if self.armed else mav.MAV_RESULT_ACCEPTED
        if cmd in (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE):
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _arm(self, arm: bool, *, force: bool, now_s: float) -> int:
        if arm:
            if self.flying_state != "landed":
                return mav.MAV_RESULT_ACCEPTED if self.armed else mav.MAV_RESULT_DENIED
            self.armed = True
            return mav.MAV_RESULT_ACCEPTED
        if self.flying_state == "landed":
            self.armed = False
            return mav.MAV_RESULT_ACCEPTED
        if not force:
            return mav.MAV_RESULT_DENIED
        self.sim.emergency()  # motors cut: it falls where it is
        self.armed = False
        self._enter(mp.PX4_HOLD, now_s)
        return mav.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: mp.Px4Mode, now_s: float) -> int:
        if mode == mp.PX4_OFFBOARD:
            if not self._stream_alive(now_s):
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            if self.armed and self.flying_state == "landed":
                return mav.MAV_RESULT_TEMPORARILY_REJECTED  # take off first (PX4 would spin up)
            self.loop.reset()
            self._enter(mode, now_s)
            return mav.MAV_RESULT_ACCEPTED
        if mode == mp.PX4_HOLD:
            self._enter(mode, now_s)
            return mav.MAV_RESULT_ACCEPTED
        if mode == mp.PX4_LAND:
            if self.flying_state == "landed":
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self._land(precision=False, now_s=now_s)
            return mav.MAV_RESULT_ACCEPTED
        if mode == mp.PX4_PRECLAND:
            if self.flying_state == "landed":
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self._land(precision=True, now_s=now_s)
            return mav.MAV_RESULT_ACCEPTED
        if mode.main in mp.PX4_MAIN.values():
            return mav.MAV_RESULT_TEMPORARILY_REJECTED  # modes this fake does not fly
        return mav.MAV_RESULT_UNSUPPORTED

    def _land(self, *, precision: bool, now_s: float) -> None:
        self._precision = precision
        self._target_lost_since = None
        if precision:
            self._enter(mp.PX4_PRECLAND, now_s)
        else:
            self.sim.land()
            self._enter(mp.PX4_LAND, now_s)

    def _enter(self, mode: mp.Px4Mode, now_s: float) -> None:
        if mode != self.mode:
            self.events.modes.append((now_s, mode.name))
        if mode == mp.PX4_HOLD:
            self._hold_xy = self.position_ned()[:2].copy()
        self.mode = mode

    # -- streams ----------------------------------------------------------------------

    def on_setpoint(self, msg: object, now_s: float) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED; False (ignored) unless a body velocity setpoint."""
        frame = getattr(msg, "coordinate_frame", -1)
        if frame not in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            return False
        mask = int(getattr(msg, "type_mask", 0))
        if not mp.is_velocity_setpoint(mask):
            return False
        yaw_rate = 0.0 if mask & mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else msg.yaw_rate  # type: ignore[attr-defined]
        v_frd = np.array([msg.vx, msg.vy, msg.vz, yaw_rate], dtype=np.float64)  # type: ignore[attr-defined]
        if not np.all(np.isfinite(v_frd)):
            return False
        self.setpoint = Setpoint(mp.frd_to_flu(v_frd), now_s)
        return True

    def on_landing_target(self, msg: object, now_s: float) -> bool:
        """A LANDING_TARGET; only positions in MAV_FRAME_LOCAL_NED are used (as PX4 does)."""
        local = getattr(msg, "frame", -1) == mav.MAV_FRAME_LOCAL_NED
        if not getattr(msg, "position_valid", 0) or not local:
            return False
        ned = np.array([msg.x, msg.y, msg.z], dtype=np.float64)  # type: ignore[attr-defined]
        if not np.all(np.isfinite(ned)):
            return False
        self.target = Target(ned, now_s)
        return True

    def _stream_alive(self, now_s: float) -> bool:
        sp = self.setpoint
        return sp is not None and now_s - sp.t_s <= self.params.offboard_loss_s

    # -- time -------------------------------------------------------------------------

    def step(self, dt_s: float, now_s: float) -> None:
        """Advance the flight by ``dt_s``: failsafes, the mode's controller, the physics."""
        fs = self.flying_state
        if self.mode == mp.PX4_TAKEOFF and fs == "hovering":
            self._enter(mp.PX4_HOLD, now_s)
        if self.mode == mp.PX4_OFFBOARD:
            self._fly_offboard(dt_s, now_s)
        elif self.mode == mp.PX4_PRECLAND:
            self._fly_precland(dt_s, now_s)
        elif self.mode == mp.PX4_HOLD and fs in ("hovering", "flying"):
            self.sim.world.drone.command(HOVER)
        self.sim.step(dt_s)
        self._after_step(now_s)

    def _fly_offboard(self, dt_s: float, now_s: float) -> None:
        if not self._stream_alive(now_s):
            action = self.params.offboard_loss_action
            self.events.failsafes.append((now_s, f"offboard setpoints lost -> {action}"))
            if action == "land":
                self._land(precision=False, now_s=now_s)
            else:
                self._enter(mp.PX4_HOLD, now_s)
                self.sim.world.drone.command(HOVER)
            return
        assert self.setpoint is not None
        drone = self.sim.world.drone
        if drone.state.flying_state not in ("hovering", "flying"):
            return
        measured = drone.velocity_body_xy()
        drone.command(self.loop.update(self.setpoint.v_flu, measured, dt_s))
        self.events.setpoints_flown += 1

    def _fly_precland(self, dt_s: float, now_s: float) -> None:
        p = self.params
        drone = self.sim.world.drone
        if drone.state.flying_state in ("landing", "landed"):
            return
        tgt = self.target
        fresh = tgt is not None and now_s - tgt.t_s <= p.pld_btout_s
        pos = self.position_ned()
        if not fresh:
            self._target_lost_since = self._target_lost_since or now_s
            if now_s - self._target_lost_since > p.pld_srch_tout_s:
                self.events.failsafes.append((now_s, "precland: no target -> normal landing"))
                self._land(precision=False, now_s=now_s)
                return
            goal = tgt.ned_m[:2] if tgt is not None else pos[:2]
            vz_up = 0.0
        else:
            assert tgt is not None
            self._target_lost_since = None
            goal = tgt.ned_m[:2]
            err = float(np.hypot(*(goal - pos[:2])))
            height = self.height_m()
            if err <= p.pld_hacc_rad_m and height <= p.pld_fappr_alt_m + self._gear_m:
                self.sim.land()  # final approach: straight down
                return
            vz_up = -p.land_speed_mps if err <= p.pld_hacc_rad_m else 0.0
        err_ned = np.array([goal[0] - pos[0], goal[1] - pos[1], 0.0])
        v_ned = 1.0 * err_ned
        speed = float(np.hypot(v_ned[0], v_ned[1]))
        if speed > p.precland_speed_mps:
            v_ned *= p.precland_speed_mps / speed
        v_frd = mp.ned_to_body(v_ned, self.yaw_ned())
        v_flu = np.array([v_frd[0], -v_frd[1], vz_up, 0.0])
        drone.command(self.loop.update(v_flu, drone.velocity_body_xy(), dt_s))

    def _after_step(self, now_s: float) -> None:
        fs = self.flying_state
        if fs != "landed":
            self._was_airborne = True
            self._landed_since = None
            return
        if self._was_airborne:
            self._landed_since = self._landed_since or now_s
            if self.armed and now_s - self._landed_since >= self.params.disarm_land_s:
                self.armed = False
            if self.mode in (mp.PX4_LAND, mp.PX4_PRECLAND, mp.PX4_OFFBOARD):
                self._enter(mp.PX4_HOLD, now_s)

    def reboot(self, now_s: float) -> None:
        """The autopilot restarts its software (the airframe keeps flying, as in SITL):
        every stream and the mode are forgotten; in the air it comes back holding."""
        self.setpoint = None
        self.target = None
        self._precision = False
        self.loop.reset()
        self._enter(mp.PX4_HOLD, now_s)
        if self.flying_state in ("hovering", "flying"):
            self.sim.world.drone.command(HOVER)
