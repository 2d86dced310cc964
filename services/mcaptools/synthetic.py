"""A synthetic, self-consistent run for exercising the MCAP tools.

``synthetic_run`` yields what a recorder would receive during one simple
landing: 856x480 frames of a pad on a textured ground, the detection, track,
IBVS status, velocity commands, altitude, state and simulator truth that go
with them, each as ``(key_expr, payload_bytes, log_time_ns)`` built with
``schemas``. The motion is a smooth exponential approach and descent, not a
simulation of the controller: it exists so the writer, recovery, inspection
and report can be tested and benchmarked on realistic message mixes and
sizes without the services.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

import schemas
from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import CameraPose, PadPose, project_pad_points, wrap_angle
from helipad.pad import DEFAULT_PAD_SPEC, PadSpec
from schemas import keys

FRAME_PERIOD_NS = 33_333_333


@dataclass(frozen=True)
class SyntheticRun:
    """Shape of the synthetic landing.

    Attributes
    ----------
    duration_s : float
        Length of the run (30 fps frames).
    start_xy_m, start_z_m, start_yaw_rad
        Drone start relative to the pad at the origin.
    search_s : float
        Time before the first detection (the tracker is "searching").
    tau_s : float
        Time constant of the approach.
    encoding : str
        Camera frames, ``mono8`` or ``bgr8``.
    t0_ns : int
        Stamp of the first frame.
    """

    duration_s: float = 10.0
    start_xy_m: tuple[float, float] = (1.2, -0.8)
    start_z_m: float = 4.0
    start_yaw_rad: float = 0.6
    search_s: float = 0.5
    tau_s: float = 1.8
    encoding: str = "mono8"
    t0_ns: int = 1_700_000_000_000_000_000


def _ground(camera: CameraIntrinsics, rng: np.random.Generator) -> np.ndarray:
    noise = rng.normal(110.0, 40.0, (camera.height_px // 8, camera.width_px // 8))
    base = cv2.resize(noise, (camera.width_px, camera.height_px), interpolation=cv2.INTER_CUBIC)
    return np.clip(base, 0, 255).astype(np.uint8)


def _frame(
    ground: np.ndarray, camera: CameraIntrinsics, pose: CameraPose, pad: PadSpec, noise: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A test-pattern frame (white disc, dark H) and the H vertices / centre in pixels."""
    image = ground.copy()
    angles = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    ring_p = pad.ring_outer_radius_m * np.column_stack([np.cos(angles), np.sin(angles)])
    ring_uv = project_pad_points(camera, pose, PadPose(), ring_p)
    h_uv = project_pad_points(camera, pose, PadPose(), pad.h_vertices_m())
    center_uv = project_pad_points(camera, pose, PadPose(), np.zeros((1, 2)))[0]
    cv2.fillPoly(image, [np.round(ring_uv).astype(np.int32)], 235)
    cv2.fillPoly(image, [np.round(h_uv).astype(np.int32)], 30)
    return cv2.add(image, noise), h_uv, center_uv


def synthetic_run(
    run: SyntheticRun = SyntheticRun(),
    *,
    seed: int = 0,
    vehicle: str = keys.DEFAULT_VEHICLE,
    camera: CameraIntrinsics = BEBOP2,
    pad: PadSpec = DEFAULT_PAD_SPEC,
) -> Iterator[tuple[str, bytes, int]]:
    """Yield ``(key_expr, payload, log_time_ns)`` in (near) receive order."""
    if run.encoding not in ("mono8", "bgr8"):
        raise ValueError(f"run.encoding must be mono8 or bgr8, got {run.encoding!r}")
    rng = np.random.default_rng(seed)
    ground = _ground(camera, rng)
    # Sensor noise, a few fields cycled: per-frame noise keeps compression honest.
    noises = [rng.integers(0, 8, ground.shape, dtype=np.uint8) for _ in range(4)]
    key = {spec.name: keys.key_expr(spec.name, vehicle) for spec in keys.KEYS}
    n_frames = round(run.duration_s * 30)
    landed_at: int | None = None
    for i in range(n_frames):
        t_s = i * FRAME_PERIOD_NS / 1e9
        stamp = run.t0_ns + i * FRAME_PERIOD_NS
        decay = np.exp(-t_s / run.tau_s)
        z_m = max(0.0, run.start_z_m * np.exp(-t_s / (1.4 * run.tau_s)) - 0.25)
        pose = CameraPose(
            run.start_xy_m[0] * decay,
            run.start_xy_m[1] * decay,
            max(z_m, 0.3),
            wrap_angle(run.start_yaw_rad * decay),
        )
        out: list[tuple[str, bytes, int]] = []

        def put(
            name: str, msg: schemas.Message, delay_ns: int, out: list = out, stamp: int = stamp
        ) -> None:
            out.append((key[name], schemas.encode(msg), stamp + delay_ns))

        image, h_uv, center_uv = _frame(ground, camera, pose, pad, noises[i % 4])
        if run.encoding == "bgr8":
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        put("camera/image", schemas.CameraImage.from_array(image, stamp, i), 2_000_000)
        if i % 30 == 0:
            put("camera/info", schemas.CameraInfo.from_intrinsics(camera, stamp, "sim"), 1_000_000)
            state = "landed" if landed_at is not None else "flying"
            put("state", schemas.VehicleState(stamp, state, 90.0 - t_s, "sim", True), 1_000_000)
            put(
                "bridge/status",
                schemas.BridgeStatus(
                    stamp_ns=stamp,
                    backend="sim",
                    connected=True,
                    flying_state=state,
                    safety_state="obeying" if i else "hover_no_command",
                    hover_reason="",
                    latency_p50_ms=7.0,
                    latency_p95_ms=9.0,
                    latency_p99_ms=14.0,
                    latency_count=i,
                    render_p50_ms=6.0,
                    render_p95_ms=7.5,
                    frames_published=i,
                    frames_skipped=0,
                    commands_accepted=i,
                    commands_rejected=0,
                    commands_clamped=0,
                    commands_held=0,
                    watchdog_trips=0,
                    ibvs_lost=0,
                    undecodable=0,
                    last_command="takeoff",
                    last_command_stamp_ns=run.t0_ns,
                    last_command_accepted=True,
                ),
                1_200_000,
            )
        if i % 6 == 0:
            put("altitude", schemas.Altitude(stamp, i // 6, z_m, "sim"), 1_500_000)
        truth = schemas.SimTruth(
            stamp,
            i,
            pose.x_m,
            pose.y_m,
            z_m,
            0.0,
            0.0,
            pose.yaw_rad,
            -pose.x_m / run.tau_s,
            -pose.y_m / run.tau_s,
            0.0,
            0.0,
            0.0,
            0.0,
        )
        put("sim/truth", truth, 500_000)
        corners = schemas.corners_from_array(h_uv)
        radius_px = float(np.hypot(*(h_uv[0] - center_uv))) * 1.3
        searching = t_s < run.search_s
        if searching and i % 6 == 0:
            small = cv2.resize(image, (camera.width_px // 2, camera.height_px // 2))
            _, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 70])
            put(
                "camera/search",
                schemas.SearchFrame(
                    stamp,
                    i,
                    small.shape[1],
                    small.shape[0],
                    camera.width_px,
                    camera.height_px,
                    "jpeg",
                    jpeg.tobytes(),
                ),
                6_000_000,
            )
        if i == round(run.search_s * 30 * 0.8):
            put(
                "detection",
                schemas.Detection(
                    stamp,
                    i,
                    True,
                    tuple(center_uv),
                    radius_px,
                    corners,
                    0.02,
                    0.03,
                    0.25,
                    False,
                    40.0,
                ),
                60_000_000,
            )
        x, y = h_uv.min(axis=0)
        w, h = h_uv.max(axis=0) - h_uv.min(axis=0)
        status = "searching" if searching else "tracking"
        zeros = schemas.corners_from_array(np.zeros((12, 2)))
        put(
            "track",
            schemas.Track(
                stamp,
                i,
                status,
                "" if not searching else "no detection yet",
                (x, y, w, h) if not searching else (0.0, 0.0, 0.0, 0.0),
                corners if not searching else zeros,
                -1 if searching else 12,
            ),
            8_000_000,
        )
        if not searching and landed_at is None:
            error = float(np.hypot(pose.x_m, pose.y_m) + abs(pose.yaw_rad) * 0.3) * 0.4
            vx, vy = -pose.x_m / run.tau_s, -pose.y_m / run.tau_s
            vz = -0.4 if z_m > 0.3 else 0.0
            wz = -pose.yaw_rad / run.tau_s
            phase = "servoing" if z_m > 0.3 else "landing"
            put(
                "ibvs/status",
                schemas.IbvsStatus(
                    stamp,
                    i,
                    phase,
                    error,
                    "l2_norm_normalised_xy",
                    vx,
                    vy,
                    vz,
                    wz,
                    0.5,
                    max(z_m, 0.3),
                ),
                11_000_000,
            )
            put(
                "cmd/velocity",
                schemas.VelocityCommand(stamp, i, vx, vy, vz, wz),
                11_500_000 + int(rng.integers(0, 4_000_000)),
            )
            if z_m <= 0.3:
                put("cmd/land", schemas.LandCommand(stamp, "error converged"), 12_000_000)
                landed_at = i
        elif landed_at is not None and i == landed_at + 15:
            put(
                "ibvs/status",
                schemas.IbvsStatus(
                    stamp, i, "landed", 0.0, "l2_norm_normalised_xy", 0, 0, 0, 0, 0.5, 0.0
                ),
                11_000_000,
            )
        yield from sorted(out, key=lambda item: item[2])
