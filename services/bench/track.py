"""``helipad bench track``: cost of one full tracking step, and the flights it runs on.

The flights are rendered sequences (856x480, 30 fps, the Bebop 2 camera, the default
pad ``helipad.pad.DEFAULT_PAD_SPEC``) that the tracker's tests use too, so the benchmark measures
the same work the tests check: a descent from 5 m to 1 m while yawing at
45 deg/s and drifting, a sideways sweep at 1 m/s, a slow low pass, a fast
pass at 1.5 m, and a flight that loses the pad, under changing light, noise,
vignetting, blur and JPEG. The reference is ArUco ``detectMarkers`` (DICT_4X4_50,
default parameters, as ``helipad bench range``) on the same frames, interleaved with
the tracker so a loaded machine slows both alike; both are timed in thread CPU.
``track_real_frames`` runs detector and tracker over a folder of real frames
(``--real DIR`` prints its report).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import CameraPose, PadPose
from helipad.pad import DEFAULT_PAD_SPEC, PadSpec

if TYPE_CHECKING:
    from helipad.render import RenderConditions

FPS = 30.0
FLIGHTS = ("descent", "sweep", "low", "fast", "leave")


@dataclass(frozen=True)
class FlightFrame:
    """One rendered frame of a flight and its ground truth.

    Attributes
    ----------
    seq, stamp_ns : int
        Frame number and capture time.
    image : ndarray, (H, W) uint8
    corners_uv : ndarray, (12, 2)
        True corners in the pad's label order (``PadSpec.corners_m``).
    center_uv : ndarray, (2,)
    radius_px : float
        Mean image radius of the ring's outer edge.
    fully_visible : bool
        Whether the whole ring is in the image.
    pose : CameraPose
    occluder_uv : ndarray, (4,)
        ``(u0, v0, u1, v1)`` of the occluding slab, zeros when there is none.
    """

    seq: int
    stamp_ns: int
    image: NDArray[np.uint8]
    corners_uv: NDArray[np.float64]
    center_uv: NDArray[np.float64]
    radius_px: float
    fully_visible: bool
    pose: CameraPose
    occluder_uv: NDArray[np.float64]

    def corners_hidden(self, margin_px: float = 0.0) -> bool:
        """Whether any true corner is outside the image or under the occluder."""
        c = self.corners_uv
        h, w = self.image.shape[:2]
        outside = (c[:, 0] < margin_px) | (c[:, 0] > w - 1 - margin_px)
        outside |= (c[:, 1] < margin_px) | (c[:, 1] > h - 1 - margin_px)
        u0, v0, u1, v1 = self.occluder_uv
        covered = (c[:, 0] >= u0) & (c[:, 0] < u1) & (c[:, 1] >= v0) & (c[:, 1] < v1)
        return bool(np.any(outside | covered))


def flight_poses(name: str, fps: float = FPS) -> list[CameraPose]:
    """Camera poses of a named flight over a pad at the world origin, yaw 0.

    * ``descent``: 5 m -> 1 m at 0.5 m/s, yawing at +45 deg/s (a full turn,
      so the labels cross the H's half-turn symmetry and the +-pi boundary
      twice), drifting up to about 1 m/s while high and less as the room in
      the view shrinks.
    * ``sweep``: 2.5 m, side to side at up to 1 m/s, yawing at -45 deg/s.
    * ``low``: 1.3 m -> 1.0 m, a slow sway, yaw swinging at up to 45 deg/s.
    * ``fast``: 1.5 m, side to side along the image's long axis at up to
      1 m/s (12 px per frame), yaw swaying at up to 45 deg/s.
    * ``leave``: 2.5 m, accelerating sideways to 1 m/s until the pad has left
      the view (its first corner leaves about 0.7 s in), yawing at 45 deg/s.

    A small camera tilt wobble (under 1 deg) keeps the view from being an
    exact similarity of the pad.
    """
    yaw_rate = math.radians(45.0)
    if name == "descent":
        n = int(8.0 * fps)
    elif name == "sweep":
        n = int(6.0 * fps)
    elif name == "low":
        n = int(4.0 * fps)
    elif name in ("fast", "leave"):
        n = int(3.0 * fps)
    else:
        raise ValueError(f"unknown flight {name!r}; known: {', '.join(FLIGHTS)}")
    poses = []
    for k in range(n):
        t = k / fps
        wobble = 0.012 * math.sin(2.1 * t), 0.012 * math.cos(1.7 * t + 0.4)
        if name == "descent":
            z = 5.0 - 0.5 * t
            room = max(0.0, 0.455 * z - 0.42)  # metres the pad centre can stray
            a = 0.47 * room
            x, y = a * math.sin(1.0 * t), a * math.sin(0.8 * t + 0.6)
            yaw = 0.3 + yaw_rate * t
        elif name == "sweep":
            z = 2.5
            x, y = 0.15 * math.sin(0.9 * t), 0.68 * math.sin(1.45 * t)
            yaw = 1.0 - yaw_rate * t
        elif name == "low":
            z = 1.3 - 0.075 * t
            x, y = 0.05 * math.sin(2.0 * t), 0.06 * math.sin(2.6 * t + 1.0)
            yaw = -0.5 + (yaw_rate / 1.3) * math.sin(1.3 * t)
        elif name == "fast":
            z = 1.5
            x, y = 0.04 * math.sin(1.1 * t), 0.6 * math.sin(1.67 * t)
            yaw = 0.15 * math.sin(5.2 * t)
        else:
            z = 2.5
            s = t * t if t < 0.5 else 0.25 + (t - 0.5)  # 2 m/s^2 up to 1 m/s
            x, y = 0.1, 0.8 + s
            yaw = 0.2 + yaw_rate * t
        poses.append(CameraPose(x, y, z, yaw, wobble[0], wobble[1]))
    return poses


def flight_conditions(name: str, n: int) -> list[RenderConditions]:
    """Per-frame camera conditions: light swinging 0.55x-1.45x, noise, vignetting,
    a light gradient, motion blur and (but on ``low``) JPEG at quality 85.

    Gain is quantised to 0.05 so the renderer's light-field cache is reused.
    """
    from helipad.render import RenderConditions

    out = []
    phase = {"descent": 0.0, "sweep": 1.0, "low": 2.0, "fast": 3.0}.get(name, 0.0)
    for k in range(n):
        t = k / FPS
        gain = round((1.0 + 0.45 * math.sin(2 * math.pi * t / 5.0 + phase)) * 20) / 20
        out.append(
            RenderConditions(
                gain=gain,
                noise_sigma=3.0,
                vignetting=0.25,
                gradient=0.15,
                gradient_angle_rad=phase,
                blur_px=3.0 if name == "fast" else 1.0,  # 12 px/frame: a visible smear
                blur_angle_rad=0.0 if name == "fast" else 0.5,
                jpeg_quality=85 if name != "low" else None,
            )
        )
    return out


def render_flight(
    name: str,
    seed: int,
    *,
    pad: PadSpec = DEFAULT_PAD_SPEC,
    camera: CameraIntrinsics = BEBOP2,
    occluder: tuple[int, int, int] | None = None,
) -> Iterator[FlightFrame]:
    """Render a named flight frame by frame (fixed seed: same images).

    Parameters
    ----------
    name : str
        One of ``FLIGHTS``.
    seed : int
        Seeds the ground texture, clutter and sensor noise.
    occluder : (first_seq, slide_frames, last_seq), optional
        From ``first_seq`` to ``last_seq`` (inclusive) a noisy grey slab
        covers the pad; it slides in from the left over ``slide_frames``.
    """
    from helipad.geometry import project_pad_points
    from helipad.render import make_background, render_view

    rng = np.random.default_rng(seed)
    background = make_background(
        camera,
        rng,
        kind=("paving", "grass", "concrete")[seed % 3],
        size_m=8.0,
        keep_clear=((0.0, 0.0, 0.65),),
    )
    poses = flight_poses(name)
    conditions = flight_conditions(name, len(poses))
    pad_pose = PadPose()
    ring = pad.ring_outer_radius_m * np.column_stack(
        [np.cos(np.linspace(0, 2 * np.pi, 32)), np.sin(np.linspace(0, 2 * np.pi, 32))]
    )
    slab = (rng.random((camera.height_px, camera.width_px)) * 40 + 100).astype(np.uint8)
    for seq, (pose, cond) in enumerate(zip(poses, conditions, strict=True)):
        view = render_view(pad, camera, pose, pad_pose, rng, cond, background=background)
        image = view.image
        ring_uv = project_pad_points(camera, pose, pad_pose, ring)
        radius = float(np.mean(np.linalg.norm(ring_uv - view.center_uv, axis=1)))
        occluded = np.zeros(4)  # u0, v0, u1, v1 of the slab (empty when none)
        if occluder is not None and occluder[0] <= seq <= occluder[2]:
            frac = min(1.0, (seq - occluder[0] + 1) / max(occluder[1], 1))
            u0 = int(view.center_uv[0] - 1.3 * radius)
            u1 = int(u0 + frac * 2.6 * radius)
            v0, v1 = int(view.center_uv[1] - 1.3 * radius), int(view.center_uv[1] + 1.3 * radius)
            u0c, v0c = max(u0, 0), max(v0, 0)
            image = image.copy()
            image[v0c:v1, u0c:u1] = slab[v0c:v1, u0c:u1]
            occluded = np.array([u0, v0, u1, v1], dtype=np.float64)
        yield FlightFrame(
            seq,
            round(seq * 1e9 / FPS),
            image,
            view.corners_uv,
            view.center_uv,
            radius,
            view.fully_visible,
            pose,
            occluded,
        )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="one full tracking step (Median Flow + check + 12 corners)")
    p.add_argument("--flight", choices=FLIGHTS, default="descent")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--real", metavar="DIR", help="also run over real frames (labels.csv, images/)")
    p.add_argument("--profile", default="mat", help="pad profile for --real (default mat)")
    p.add_argument("--json", action="store_true", help="print a JSON line last")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import time

    import cv2

    from helipad.corners import half_turn_relabel
    from helipad.detect import detect
    from helipad.track import SEARCHING, TRACKING, Tracker
    from services.benchutil import percentiles, timed_ms
    from services.cli.commands.bench import machine_line

    cv2.setNumThreads(1)
    pad = DEFAULT_PAD_SPEC  # the pad render_flight draws
    frames = list(render_flight(args.flight, args.seed, pad=pad))
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    aruco.detectMarkers(frames[0].image)  # warm-up
    tracker = Tracker(pad)
    step_ms: list[float] = []
    step_cpu_ms: list[float] = []
    aruco_cpu_ms: list[float] = []
    tracked = 0
    for f in frames:
        _, _, ms = timed_ms(aruco.detectMarkers, f.image)
        aruco_cpu_ms.append(ms)
        res, dt, dc = timed_ms(tracker.on_frame, f.seq, f.stamp_ns, f.image)
        if res.status == TRACKING:
            step_ms.append(dt)  # only frames that ran the full step
            step_cpu_ms.append(dc)
            tracked += 1
        elif res.status == SEARCHING:
            det = detect(f.image, pad)
            if det and tracker.on_detection(det, f.seq):
                tracked += 1
    # Catch-up: a detection delivered 9 frames (300 ms) late, at several points.
    late = 9
    catchup_ms: list[float] = []
    catchup_ok = 0
    starts = range(0, len(frames) - late - 1, 20)
    for k in starts:
        det = detect(frames[k].image, pad)
        if not det:
            continue
        t = Tracker(pad)
        for f in frames[k : k + late + 1]:
            t.on_frame(f.seq, f.stamp_ns, f.image)
        t0 = time.perf_counter()
        caught = t.on_detection(det, frames[k].seq)
        catchup_ms.append((time.perf_counter() - t0) * 1e3)
        truth = frames[k + late].corners_uv
        if caught and caught.corners_uv is not None:
            err = min(
                np.abs(caught.corners_uv - truth).max(),
                np.abs(caught.corners_uv - half_turn_relabel(truth)).max(),
            )
            catchup_ok += int(err < 2.0)
    fraction = tracked / len(frames)
    p50, p95 = percentiles(step_ms).values()
    c50, c95 = percentiles(catchup_ms).values()
    print(f"machine: {machine_line()}, cv2 threads 1")
    print(
        f"flight {args.flight} seed {args.seed}: {len(frames)} frames 856x480, "
        f"tracked {fraction:.4f}"
    )
    cpu50, cpu95 = percentiles(step_cpu_ms).values()
    a50, a95 = percentiles(aruco_cpu_ms).values()
    print(
        f"tracking step (pyramid + Median Flow + area check + 12 corners): "
        f"median {p50:.2f} ms, p95 {p95:.2f} ms wall over {len(step_ms)} steps "
        f"(CPU: median {cpu50:.2f} ms, p95 {cpu95:.2f} ms)"
    )
    print(
        f"ArUco detectMarkers on the same frames: CPU median {a50:.2f} ms, p95 {a95:.2f} ms; "
        f"tracking step / ArUco at the median {cpu50 / a50:.3f}x, at p95 {cpu95 / a95:.3f}x"
    )
    print(
        f"catch-up of {late} frames: median {c50:.2f} ms, p95 {c95:.2f} ms; "
        f"corners within 2 px in {catchup_ok}/{len(catchup_ms)}"
    )
    if args.real:
        real = track_real_frames(args.real, args.profile)
        real.pop("statuses")
        real.pop("reasons")
        print(f"real frames ({args.profile}): {json.dumps(real)}")
    if args.json:
        print(
            json.dumps(
                {
                    "frames": len(frames),
                    "track_ms": {"p50": round(p50, 3), "p95": round(p95, 3)},
                    "tracked_fraction": round(fraction, 4),
                    "track_cpu_ms": {"p50": round(cpu50, 3), "p95": round(cpu95, 3)},
                    "aruco_cpu_ms": {"p50": round(a50, 3), "p95": round(a95, 3)},
                    "track_over_aruco": round(cpu50 / a50, 4),
                    "catchup_ms": {"p50": round(c50, 3), "p95": round(c95, 3), "frames": late},
                }
            )
        )
    return 0


def track_real_frames(dataset_dir: str, profile: str = "mat", params: Any = None) -> dict:
    """Run detector + tracker over a labelled folder of real frames, in order.

    ``dataset_dir`` holds ``labels.csv`` (``file``, ..., ``kind`` = pad /
    partial / none) and ``images/``. While searching, each frame goes to the
    detector (as on ``camera/search``); a detection starts a track on that
    frame. Frames are numbered by their position in the file. ``params``
    (a ``TrackParams``) overrides the tracker's defaults.

    Returns
    -------
    dict
        ``frames``, per-kind frame counts, ``tracked_pad_fraction`` (tracked
        frames of kind ``pad`` after the first detection over those frames),
        ``continued_frames`` (tracked frames the tracker carried on from the
        previous frame, not started by a detection on that frame),
        ``tracked_none_frames`` (tracks on frames without a pad),
        ``handbacks`` (tracks ended, by cause), ``detections`` and the
        per-frame statuses.
    """
    import csv
    import os

    import cv2

    from helipad.detect import detect
    from helipad.pad import get_profile
    from helipad.track import SEARCHING, TRACKING, Tracker

    pad = get_profile(profile)
    with open(os.path.join(dataset_dir, "labels.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    tracker = Tracker(pad) if params is None else Tracker(pad, params)
    statuses: list[str] = []
    kinds: list[str] = []
    reasons: list[str] = []
    started_here: list[bool] = []
    for seq, row in enumerate(rows):
        read = cv2.imread(os.path.join(dataset_dir, "images", row["file"]), cv2.IMREAD_GRAYSCALE)
        if read is None:
            raise ValueError(f"unreadable image {row['file']!r} in {dataset_dir}")
        image = np.asarray(read, dtype=np.uint8)
        stamp_ns = round(seq * 2e9 / FPS)  # every second frame of a 30 fps video
        res = tracker.on_frame(seq, stamp_ns, image)
        if res.status == SEARCHING:
            det = detect(image, pad)
            started = tracker.on_detection(det, seq) if det else None
            res = started or res
        statuses.append(res.status)
        started_here.append(res.detection_seq == seq)
        kinds.append(row["kind"])
        reasons.append(res.reason)
    first = next((i for i, s in enumerate(statuses) if s == TRACKING), len(statuses))
    continued = sum(
        s == TRACKING and not started for s, started in zip(statuses, started_here, strict=True)
    )
    pad_after = [s for s, k in zip(statuses[first:], kinds[first:], strict=True) if k == "pad"]
    st = tracker.stats
    return {
        "frames": len(rows),
        "kinds": {k: kinds.count(k) for k in sorted(set(kinds))},
        "first_tracked": first,
        "tracked_pad_fraction": (pad_after.count(TRACKING) / len(pad_after)) if pad_after else 0.0,
        "continued_frames": continued,
        "tracked_none_frames": sum(
            s == TRACKING for s, k in zip(statuses, kinds, strict=True) if k == "none"
        ),
        "handbacks": {
            "total": st.tracks_lost,
            "check": st.lost_by_check,
            "flow": st.lost_by_flow,
            "corners": st.lost_by_corners,
        },
        "detections": st.detections_used,
        "statuses": statuses,
        "reasons": reasons,
    }
