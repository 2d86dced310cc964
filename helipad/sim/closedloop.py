"""The closed loop in one process: world -> camera -> perception -> landing -> PCMD -> drone.

Schedule (message time; one tick is 1/60 s, the least common multiple of
the rates): the camera renders every 2 ticks (30 fps), its frames reach the
servo through the video link (``helipad.sim.video``: latency, jitter, burst
losses; ideal by default; the H.264 codec around it is the perception's) still stamped
with their capture time, the bridge sends a
PCMD every 3 ticks (20 Hz) from the newest velocity command that has
cleared the link latency, the altitude and speed sensors report at their own
rates (5 Hz by default). The dynamics integrate at 240 Hz.

Perception is pluggable:

* ``VisionPerception`` (``helipad.sim.vision``, ``vision_factory``) renders the frame and runs the
  real chain (detector until first found, then the tracker);
* ``OraclePerception`` projects the true corners (``helipad.geometry``) with
  pixel noise: **oracle features, not the vision chain**, for fast tests of
  the control law only.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import points_in_frame, project_pad_points, wrap_angle
from helipad.ibvs import IbvsParams
from helipad.landing import LandingController, LandingParams
from helipad.pad import PadSpec
from helipad.pad_estimate import PadFilterParams
from helipad.pcmd import VelocityLoop, VelocityMapParams
from helipad.reference import Reference, reference_from_pose
from helipad.servo_settings import LAW_DESCRIPTIONS, ServoSettings, ibvs_params_for_law
from helipad.sim.dynamics import DroneParams, DroneState
from helipad.sim.scenarios import TrialSetup
from helipad.sim.sensors import AltitudeSensor, SpeedSensor
from helipad.sim.video import UndecodableFrameError, VideoLink, VideoLinkParams
from helipad.sim.world import Truth, World, drone_pose_for_camera
from schemas.phases import Phase

__all__ = [
    "LAW_DESCRIPTIONS",
    "LoopParams",
    "TrialResult",
    "ibvs_params_for_law",
    "loop_params_for_law",
    "loop_params_from",
    "oracle_factory",
    "run_trial",
]

TICK_HZ = 60
CAMERA_EVERY = 2
PCMD_EVERY = 3
SUBSTEPS = 4


def tick_stamp_ns(k: int) -> int:
    """Message time of tick ``k``."""
    return (k * 1_000_000_000) // TICK_HZ


class Perception(Protocol):
    """Turns one camera instant into 12 labelled corners (pixels) or ``None``.

    ``observe`` may raise ``UndecodableFrameError`` (the frame never reaches the services);
    ``lose`` is told of a frame the video link lost, which a codec still encodes.
    """

    name: str

    def observe(
        self, seq: int, stamp_ns: int, truth: Truth, altitude_m: float | None = None
    ) -> NDArray[np.float64] | None: ...

    def lose(self, seq: int, stamp_ns: int, truth: Truth) -> None: ...


class OraclePerception:
    """ORACLE features: true corners projected, plus pixel noise; not the vision chain.

    A view counts as lost when any corner comes within ``margin_px`` of the
    image border (a tracker could not extract it there).
    """

    name = "oracle"

    def __init__(
        self,
        pad: PadSpec,
        camera: CameraIntrinsics,
        rng: np.random.Generator,
        *,
        noise_px: float = 0.3,
        margin_px: float = 3.0,
    ) -> None:
        self.pad, self.camera, self._rng = pad, camera, rng
        self.noise_px, self.margin_px = noise_px, margin_px
        self._corners_m = pad.corners_m()

    def observe(
        self, seq: int, stamp_ns: int, truth: Truth, altitude_m: float | None = None
    ) -> NDArray[np.float64] | None:
        if truth.camera.z_m <= 0.05:
            return None
        uv = project_pad_points(self.camera, truth.camera, truth.pad, self._corners_m)
        c = self.camera
        if not points_in_frame(uv, c.width_px, c.height_px, self.margin_px):
            return None
        return uv + self._rng.normal(0.0, self.noise_px, size=uv.shape)

    def lose(self, seq: int, stamp_ns: int, truth: Truth) -> None:
        """Nothing to do: the oracle has no codec."""


@dataclass(frozen=True)
class LoopParams:
    """How the closed loop is run.

    Attributes
    ----------
    max_time_s : float
        A trial that has not landed by then fails.
    latency_s : float
        Link + processing delay of a velocity command before the bridge sees it.
    video : VideoLinkParams
        Capture-to-availability latency, jitter and burst losses of the video
        (``helipad.sim.video``); default ideal, every frame available at capture.
    reference_altitude_m : float
        Height of the drone's centre above the pad in the desired view ``s*``.
    ibvs : IbvsParams
        The servo law, and the camera mount the simulated drone carries.
    landing : LandingParams
    pad_filter : PadFilterParams
        The landing's pad-velocity filter.
    drone : DroneParams
    pcmd : VelocityMapParams
    """

    max_time_s: float = 40.0
    latency_s: float = 0.05
    video: VideoLinkParams = field(default_factory=VideoLinkParams)
    reference_altitude_m: float = 1.0
    ibvs: IbvsParams = field(default_factory=IbvsParams)
    landing: LandingParams = field(default_factory=LandingParams)
    pad_filter: PadFilterParams = field(default_factory=PadFilterParams)
    drone: DroneParams = field(default_factory=DroneParams)
    pcmd: VelocityMapParams = field(default_factory=VelocityMapParams)


def loop_params_for_law(law: str, **overrides: object) -> LoopParams:
    """The closed loop with the servo law ``law`` (see ``LAW_DESCRIPTIONS``)."""
    return LoopParams(ibvs=ibvs_params_for_law(law), **overrides)  # type: ignore[arg-type]


def loop_params_from(servo: ServoSettings, **overrides: object) -> LoopParams:
    """The closed loop flying ``servo`` (what the live ``ibvs`` service would fly)."""
    return LoopParams(
        ibvs=servo.ibvs_params(),
        landing=servo.landing_params(),
        reference_altitude_m=servo.reference_altitude_m,
        **overrides,  # type: ignore[arg-type]
    )


@dataclass
class TrialResult:
    """Outcome of one closed-loop landing, with ground truth.

    ``pos_err_m``: horizontal distance from the drone's centre (not its camera) to the
    pad centre at touchdown; ``yaw_err_deg``: the drone's heading from the asked one,
    modulo 180° (the H's symmetry), at touchdown. ``series`` holds per-frame time series,
    through the drone's own land manoeuvre (phase ``landed``, error NaN) to touchdown.
    """

    scenario: str
    seed: int
    perception: str
    landed: bool
    touchdown_s: float | None
    pos_err_m: float
    yaw_err_deg: float
    events: list[str]
    series: dict[str, list[float]]
    land_issued_s: float | None = None

    def success(self, pos_tol_m: float = 0.10, yaw_tol_deg: float = 5.0) -> bool:
        return bool(self.landed and self.pos_err_m <= pos_tol_m and self.yaw_err_deg <= yaw_tol_deg)


def position_error_m(truth: Truth) -> float:
    """Horizontal distance from the drone's centre to the pad centre, metres."""
    return float(np.hypot(truth.drone.x_m - truth.pad.x_m, truth.drone.y_m - truth.pad.y_m))


def yaw_error_deg(truth: Truth, asked_yaw_rad: float) -> float:
    """|drone heading - pad yaw - asked| modulo 180°, in degrees."""
    d = wrap_angle(truth.drone.yaw_rad - truth.pad.yaw_rad - asked_yaw_rad)
    d = (d + np.pi / 2) % np.pi - np.pi / 2
    return float(abs(np.degrees(d)))


def run_trial(
    setup: TrialSetup,
    pad: PadSpec,
    perception_factory: Callable[[TrialSetup, PadSpec, CameraIntrinsics], Perception],
    loop: LoopParams | None = None,
    camera: CameraIntrinsics = BEBOP2,
    *,
    reference: Reference | None = None,
) -> TrialResult:
    """Fly one trial to touchdown (or ``max_time_s``)."""
    lp = loop or LoopParams()
    rng = np.random.default_rng([setup.seed, 0x51])
    mount = lp.ibvs.mount
    # s* is the camera's view with the drone's centre over the pad (the mount shifts it), so
    # the servo lands the centre, not the camera, on the pad.
    ref = reference or reference_from_pose(
        pad, camera, lp.reference_altitude_m, setup.asked_yaw_rad, mount=mount
    )
    ctrl = LandingController(ref, lp.ibvs, lp.landing, pad_filter=lp.pad_filter)
    # The trial's start is a camera pose (its first view): the drone is placed to give it.
    st = drone_pose_for_camera(setup.start, mount)
    world = World(
        DroneState(np.array([st.x_m, st.y_m, st.z_m]), yaw_rad=st.yaw_rad),
        setup.pad,
        setup.wind,
        np.random.default_rng([setup.seed, 0x3D]),
        drone_params=lp.drone,
        mount=mount,
    )
    perception = perception_factory(setup, pad, camera)
    altimeter = AltitudeSensor(np.random.default_rng([setup.seed, 0xA1]), setup.altitude)
    speedo = SpeedSensor(rng)
    velocity_loop = VelocityLoop(lp.pcmd)
    pending: deque[tuple[int, np.ndarray, bool]] = deque()
    latest_v = np.zeros(4)
    speed_b: np.ndarray | None = None
    land_issued_s: float | None = None
    altitude_m: float | None = None
    latency_ns = int(lp.latency_s * 1e9)
    video = VideoLink(lp.video, np.random.default_rng([setup.seed, 0x71]))
    arriving: deque[tuple[int, int, NDArray[np.float64] | None]] = deque()  # (avail, capture, xy)
    readings: deque[tuple[int, float]] = deque(maxlen=64)  # altitude (stamp, z), ~13 s at 5 Hz
    error, phase, v_body = float("nan"), ctrl.phase, np.zeros(4)
    series: dict[str, list[float]] = {
        "t_s": [],
        "error_norm": [],
        "z_m": [],
        "phase": [],
        "pos_err_m": [],
        "yaw_err_deg": [],
        "vx_mps": [],
        "vy_mps": [],
        "vz_mps": [],
        "wz_radps": [],
    }
    phase_codes = {phase: i for i, phase in enumerate(Phase)}  # searching 0 .. aborted 4
    dt_s = 1.0 / (TICK_HZ * SUBSTEPS)
    n_ticks = int(lp.max_time_s * TICK_HZ)
    for k in range(n_ticks):
        stamp = tick_stamp_ns(k)
        drone = world.drone
        if drone.state.flying_state == "landed":
            break
        # The sensors keep their own rates (5 Hz each); asking every tick is harmless.
        z = altimeter.read(stamp, float(drone.state.position_m[2]))
        if z is not None:
            readings.append((stamp, z))
            altitude_m = z
        sp = speedo.read(stamp, drone.velocity_body_xy())
        if sp is not None:
            speed_b = sp
        if k % CAMERA_EVERY == 0 and land_issued_s is None:
            # Perception runs on the frame as captured; its result reaches the servo when
            # the video link delivers the frame, still stamped with its capture time.
            avail_ns = video.deliver(stamp)
            if avail_ns is None:
                perception.lose(k // CAMERA_EVERY, stamp, world.truth())
            else:
                try:
                    corners_uv = perception.observe(
                        k // CAMERA_EVERY, stamp, world.truth(), altitude_m
                    )
                except UndecodableFrameError:
                    pass  # decoded into nothing: lost to the servo as on the link
                else:
                    xy = None if corners_uv is None else camera.normalise(corners_uv)
                    arriving.append((avail_ns, stamp, xy))
        stepped = False
        while arriving and arriving[0][0] <= stamp and land_issued_s is None:
            _, capture_ns, xy = arriving.popleft()
            reading = _reading_at(readings, capture_ns)  # the depth of the frame's instant
            if reading is not None:
                ctrl.on_altitude(*reading)
            # The step knows its own time: the frame's age is stamp - capture_ns.
            decision = ctrl.step(capture_ns, xy, now_ns=stamp)
            pending.append((stamp + latency_ns, decision.v_body, decision.land))
            error, phase, v_body = decision.error_norm, decision.phase, decision.v_body
            stepped = True
        if not stepped and k % CAMERA_EVERY == 0 and land_issued_s is None:
            held = ctrl.idle(stamp)  # frames stopped: hold once the newest are too old
            if held is not None:
                pending.append((stamp + latency_ns, held.v_body, False))
                phase, v_body = held.phase, held.v_body
        if k % CAMERA_EVERY == 0:
            truth = world.truth()
            if land_issued_s is not None:  # the drone's own land manoeuvre: truth still counts
                error, phase, v_body = float("nan"), Phase.LANDED, np.zeros(4)
            series["t_s"].append(world.t_s)
            series["error_norm"].append(error)
            series["z_m"].append(truth.drone.z_m)
            series["phase"].append(phase_codes[phase])
            series["pos_err_m"].append(position_error_m(truth))
            series["yaw_err_deg"].append(yaw_error_deg(truth, setup.asked_yaw_rad))
            for key, value in zip(("vx_mps", "vy_mps", "vz_mps", "wz_radps"), v_body, strict=True):
                series[key].append(float(value))
        while pending and pending[0][0] <= stamp:
            _, v, land = pending.popleft()
            latest_v = v
            if land and land_issued_s is None:
                drone.land()
                land_issued_s = world.t_s
        if k % PCMD_EVERY == 0 and land_issued_s is None:
            drone.command(velocity_loop.update(latest_v, speed_b, PCMD_EVERY / TICK_HZ))
        for _ in range(SUBSTEPS):
            world.advance(dt_s)
            if world.drone.state.flying_state == "landed":
                break
    truth = world.truth()
    landed = truth.flying_state == "landed"
    return TrialResult(
        scenario=setup.scenario,
        seed=setup.seed,
        perception=perception.name,
        landed=landed,
        touchdown_s=world.drone.state.touchdown_s,
        pos_err_m=position_error_m(truth),
        yaw_err_deg=yaw_error_deg(truth, setup.asked_yaw_rad),
        events=ctrl.events,
        series=series,
        land_issued_s=land_issued_s,
    )


def _reading_at(readings: deque[tuple[int, float]], stamp_ns: int) -> tuple[int, float] | None:
    """The newest altitude reading stamped at or before ``stamp_ns``."""
    for reading in reversed(readings):
        if reading[0] <= stamp_ns:
            return reading
    return None


def oracle_factory(setup: TrialSetup, pad: PadSpec, camera: CameraIntrinsics) -> Perception:
    """``OraclePerception`` seeded from the trial (oracle features, not vision)."""
    return OraclePerception(pad, camera, np.random.default_rng([setup.seed, 0x0C]))
