"""Named scenarios and the per-trial draw of a start state (deterministic for a seed).

Every trial starts airborne 2-5 m above the ground, at a random offset that
keeps the whole pad (its ring) in view, with a yaw up to ±90° away from the
asked landing orientation; scenario ``high`` starts 8-12 m up with any yaw
(docs/architecture.md §7.3).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import CameraPose, PadPose, points_in_frame, project_pad_points, wrap_angle
from helipad.pad import PadSpec
from helipad.render import RenderConditions
from helipad.sim.sensors import ALTITUDE_DEFAULT, SensorParams
from helipad.sim.video import VideoLinkParams
from helipad.sim.world import PadMotion, WindParams


@dataclass(frozen=True)
class Scenario:
    """What a scenario randomises.

    Attributes
    ----------
    name : str
    pad_speed_mps : (float, float)
        Range of the pad's speed (direction uniform).
    wind_mean_mps : (float, float)
        Range of the steady wind speed (direction uniform).
    gust_sigma_mps : float
        Gust standard deviation per component.
    wind_max_mps : float
        Cap on the total wind speed.
    conditions : str
        ``"mild"`` (a decent camera: noise, a little blur, JPEG), ``"lowlight"``
        (``RenderConditions.low_light``) or ``"random"`` (``RenderConditions.random``).
    altitude_noise_m : (float, float)
        Range of the altitude noise sigma.
    altitude_bias_m : float
        The altitude bias is uniform in ±this.
    altitude_drift_mps : float
        The altitude bias drifts (random walk) by this standard deviation per second.
    start_altitude_m : (float, float)
    yaw_offset_rad : float
        Start yaw is uniform in ±this around the asked orientation.
    video_latency_ms : (float, float)
        Range of the video's mean capture-to-availability latency, drawn per flight.
    video_jitter_ms : float
        Its standard deviation frame to frame.
    video_burst_start_p, video_burst_mean_frames : float
        Burst losses of the video (``helipad.sim.video.VideoLinkParams``).
    command_latency_ms, command_jitter_ms : float
        The Wi-Fi hop of each velocity command from the bridge to the vehicle: mean and
        standard deviation of its latency (the live ``sim`` backend; ``helipad eval``'s
        closed loop keeps its own fixed command delay, ``LoopParams.latency_s``).
    command_burst_start_p, command_burst_mean : float
        Burst losses of the commands (per command sent, mean burst length in commands).
    video_bitrate_kbps : int
        The frames cross an H.264 encoder capped at this bit rate and a decoder
        (``helipad.h264.VideoCodec``: libx264 ultrafast/zerolatency, an IDR every 30
        frames), and the tracker sees the decoded frame; 0: it sees the rendered one.
    """

    name: str
    pad_speed_mps: tuple[float, float] = (0.0, 0.0)
    wind_mean_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.0
    wind_max_mps: float = 0.0
    conditions: str = "mild"
    altitude_noise_m: tuple[float, float] = (0.02, 0.02)
    altitude_bias_m: float = 0.0
    altitude_drift_mps: float = 0.0
    start_altitude_m: tuple[float, float] = (2.0, 5.0)
    yaw_offset_rad: float = float(np.pi / 2)
    video_latency_ms: tuple[float, float] = (0.0, 0.0)
    video_jitter_ms: float = 0.0
    video_burst_start_p: float = 0.0
    video_burst_mean_frames: float = 1.0
    command_latency_ms: float = 0.0
    command_jitter_ms: float = 0.0
    command_burst_start_p: float = 0.0
    command_burst_mean: float = 1.0
    video_bitrate_kbps: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.video_bitrate_kbps <= 50_000:
            raise ValueError(
                f"video_bitrate_kbps must be in [0, 50000], got {self.video_bitrate_kbps}"
            )


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("static"),
        Scenario("moving", pad_speed_mps=(0.3, 0.3)),
        Scenario("wind", wind_mean_mps=(0.3, 1.0), gust_sigma_mps=0.4, wind_max_mps=2.0),
        Scenario("lowlight", conditions="lowlight"),
        Scenario("sonar-noise", altitude_noise_m=(0.06, 0.1), altitude_bias_m=0.1),
        Scenario(
            "full",
            pad_speed_mps=(0.0, 0.5),
            wind_mean_mps=(0.0, 1.0),
            gust_sigma_mps=0.4,
            wind_max_mps=2.0,
            conditions="random",
            altitude_noise_m=(0.02, 0.08),
            altitude_bias_m=0.08,
        ),
        # Back over the pad by GPS: 8-12 m up, pad anywhere in view, any yaw.
        Scenario("high", start_altitude_m=(8.0, 12.0), yaw_offset_rad=float(np.pi)),
        # A Bebop 2 as it is (still pad, calm air): the video 120-250 ms late per flight,
        # 20 ms of jitter, a burst of ~3 lost frames about every 3 s (Wi-Fi); the altitude
        # at 5 Hz with 2-5 cm of noise and a bias of up to ±5 cm drifting ~1 cm per 10 s;
        # in the live sim backend the commands cross the same Wi-Fi, 20 ± 10 ms, a burst of
        # ~2 lost commands (of 20 a second) about every 5 s; the frames H.264 coded at the
        # Bebop's 2.5 Mbit/s cap, lost after the encoder (artefacts until the next IDR).
        # The nose camera is every scenario's (``BEBOP2_MOUNT``).
        Scenario(
            "bebop",
            altitude_noise_m=(0.02, 0.05),
            altitude_bias_m=0.05,
            altitude_drift_mps=0.003,
            video_latency_ms=(120.0, 250.0),
            video_jitter_ms=20.0,
            video_burst_start_p=0.01,
            video_burst_mean_frames=3.0,
            command_latency_ms=20.0,
            command_jitter_ms=10.0,
            command_burst_start_p=0.01,
            command_burst_mean=2.0,
            video_bitrate_kbps=2500,  # helipad.h264.BEBOP_MAX_BITRATE_BPS
        ),
    )
}
#: The scenario a run or an evaluation flies when none is named.
DEFAULT_SCENARIO = "static"


def get_scenario(name: str, *, pad_speed_mps: float | None = None) -> Scenario:
    """A scenario by name; ``pad_speed_mps`` fixes the pad speed (0-0.5 m/s)."""
    try:
        sc = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
    if pad_speed_mps is not None:
        if not 0 <= pad_speed_mps <= 0.5:
            raise ValueError(f"pad_speed_mps must be in [0, 0.5], got {pad_speed_mps!r}")
        sc = replace(sc, pad_speed_mps=(pad_speed_mps, pad_speed_mps))
    return sc


@dataclass(frozen=True)
class TrialSetup:
    """One trial's draw: everything the world needs, from the seed.

    ``asked_yaw_rad`` is the landing yaw relative to the pad the reference
    asks for; ``start`` the camera pose (drone and camera coincide by default).
    """

    scenario: str
    seed: int
    start: CameraPose
    pad: PadMotion
    wind: WindParams
    altitude: SensorParams
    conditions: RenderConditions
    asked_yaw_rad: float = 0.0
    background_seed: int = 0
    frame_seed: int = 0
    extra: dict[str, float] = field(default_factory=dict)
    video: VideoLinkParams = field(default_factory=VideoLinkParams)
    #: The command path's Wi-Fi hop (the same link model as the video's).
    command_link: VideoLinkParams = field(default_factory=VideoLinkParams)
    #: H.264 bit rate cap of the frames, kbit/s (0: no codec; ``Scenario.video_bitrate_kbps``).
    video_bitrate_kbps: int = 0


def _conditions(kind: str, rng: np.random.Generator) -> RenderConditions:
    if kind == "lowlight":
        return RenderConditions.low_light()
    if kind == "random":
        return RenderConditions.random(rng)
    if kind == "mild":
        return RenderConditions(
            noise_sigma=float(rng.uniform(1.0, 2.5)),
            blur_px=float(rng.uniform(0.0, 1.5)),
            blur_angle_rad=float(rng.uniform(0, np.pi)),
            jpeg_quality=int(rng.integers(80, 96)),
            vignetting=float(rng.uniform(0.0, 0.2)),
        )
    raise ValueError(f"unknown conditions kind {kind!r}")


def pad_fully_in_view(
    camera: CameraIntrinsics,
    pose: CameraPose,
    pad_pose: PadPose,
    pad: PadSpec,
    margin_px: float = 10.0,
) -> bool:
    """Whether the pad's ring lies inside the image with ``margin_px`` to spare."""
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = pad.ring_outer_radius_m * np.column_stack([np.cos(a), np.sin(a)])
    uv = project_pad_points(camera, pose, pad_pose, ring)
    return points_in_frame(uv, camera.width_px, camera.height_px, margin_px)


def sample_trial(
    scenario: Scenario,
    seed: int,
    pad: PadSpec,
    camera: CameraIntrinsics = BEBOP2,
    *,
    asked_yaw_rad: float = 0.0,
) -> TrialSetup:
    """Draw trial ``seed`` of ``scenario`` (the same seed gives the same trial)."""
    rng = np.random.default_rng([int(seed), 0x1A4D])
    pad_pose = PadPose(0.0, 0.0, float(rng.uniform(-np.pi, np.pi)))
    z = float(rng.uniform(*scenario.start_altitude_m))
    yaw = wrap_angle(
        pad_pose.yaw_rad
        + asked_yaw_rad
        + float(rng.uniform(-scenario.yaw_offset_rad, scenario.yaw_offset_rad))
    )
    for _ in range(1000):
        # Offsets up to the widest half-footprint; rejection keeps the ring in view.
        r = float(rng.uniform(0, 0.8 * z)) ** 1.0
        a = float(rng.uniform(-np.pi, np.pi))
        start = CameraPose(r * np.cos(a), r * np.sin(a), z, yaw)
        if pad_fully_in_view(camera, start, pad_pose, pad):
            break
    else:  # pragma: no cover - the centre is always in view at 2-12 m
        start = CameraPose(0.0, 0.0, z, yaw)
    speed = float(rng.uniform(*scenario.pad_speed_mps))
    heading = float(rng.uniform(-np.pi, np.pi))
    motion = PadMotion(pad_pose, (speed * np.cos(heading), speed * np.sin(heading)))
    wind_speed = float(rng.uniform(*scenario.wind_mean_mps))
    wind_dir = float(rng.uniform(-np.pi, np.pi))
    wind = WindParams(
        mean_mps=(wind_speed * np.cos(wind_dir), wind_speed * np.sin(wind_dir)),
        gust_sigma_mps=scenario.gust_sigma_mps,
        max_speed_mps=scenario.wind_max_mps,
    )
    altitude = replace(
        ALTITUDE_DEFAULT,
        noise_sigma=float(rng.uniform(*scenario.altitude_noise_m)),
        bias=float(rng.uniform(-scenario.altitude_bias_m, scenario.altitude_bias_m)),
        bias_drift_sigma=scenario.altitude_drift_mps,
    )
    video, command_link = wifi_links(scenario, seed)
    return TrialSetup(
        scenario=scenario.name,
        seed=int(seed),
        start=start,
        pad=motion,
        wind=wind,
        altitude=altitude,
        conditions=_conditions(scenario.conditions, rng),
        asked_yaw_rad=asked_yaw_rad,
        background_seed=int(rng.integers(0, 2**31)),
        frame_seed=int(rng.integers(0, 2**31)),
        extra={
            "pad_speed_mps": speed,
            "wind_mean_mps": wind_speed,
            "video_latency_ms": video.latency_s * 1e3,
        },
        video=video,
        command_link=command_link,
        video_bitrate_kbps=scenario.video_bitrate_kbps,
    )


def wifi_links(scenario: Scenario, seed: int) -> tuple[VideoLinkParams, VideoLinkParams]:
    """The video link and the command link of flight ``seed`` of ``scenario``.

    The video's mean latency is drawn from its own stream, so the other draws of a trial
    do not depend on it (the fake Bebop draws its links here too).
    """
    latency_ms = float(np.random.default_rng([int(seed), 0x7E]).uniform(*scenario.video_latency_ms))
    video = VideoLinkParams(
        latency_ms / 1e3,
        scenario.video_jitter_ms / 1e3,
        scenario.video_burst_start_p,
        scenario.video_burst_mean_frames,
    )
    command = VideoLinkParams(
        scenario.command_latency_ms / 1e3,
        scenario.command_jitter_ms / 1e3,
        scenario.command_burst_start_p,
        scenario.command_burst_mean,
    )
    return video, command
