"""``helipad bench recorder``: how fast the run writer takes a 30 fps run.

Feeds ``RunWriter`` (writing a real file in a temporary directory) with a
synthetic landing (``services.mcaptools.synthetic``: 856x480 frames at 30 fps
plus every other key). Two passes:

* unpaced: as fast as it goes - raw MB/s and frames/s, and the cost of one
  ``write()`` of a camera frame (the receive path), median and p95;
* paced at the real 30 fps: viewing frames dropped (JPEG queue full) and the
  writer's lag behind the stream, which must stay near zero.

``--camera`` says how the camera is kept (docs/recording.md): ``raw`` frames,
``h264`` encoded by the writer, or ``bridge``: the frames first encoded to H.264
and decoded as the bebop backend does (not timed), the units sent on
``camera/video`` before each frame, as the bridge publishes them. The file's
size is also given per minute of stream.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

from services.benchutil import median_p95
from services.cli.commands.bench import machine_line


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recorder", help="MCAP run writer throughput (MB/s, frames/s)")
    p.add_argument("--seconds", type=float, default=6.0, help="length of the synthetic run")
    p.add_argument("--paced-seconds", type=float, default=3.0, help="real-time pass length")
    p.add_argument("--encoding", choices=["mono8", "bgr8"], default="mono8")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    p.add_argument(
        "--camera",
        choices=["raw", "h264", "bridge"],
        default="raw",
        help="how the camera is kept: raw frames, H.264 by the writer, the bridge's units",
    )
    p.add_argument("--json", action="store_true", help="end with one JSON line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.mcaptools.synthetic import SyntheticRun, synthetic_run
    from services.mcaptools.writer import RunWriter, WriterParams

    camera_key_suffix = "/camera/image"
    items = list(synthetic_run(SyntheticRun(duration_s=args.seconds, encoding=args.encoding)))
    if args.camera == "bridge":
        items = _as_bridge(items, camera_key_suffix)
    n_frames = sum(1 for k, _, _ in items if k.endswith(camera_key_suffix))
    raw_bytes = sum(len(p) for _, p, _ in items)
    span_s = (items[-1][2] - items[0][2]) / 1e9
    params = WriterParams(
        compression=args.compression, record_video="h264" if args.camera == "h264" else "raw"
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")
        write_ms = []
        start = time.perf_counter()
        writer = RunWriter(path, params)
        for key, payload, log_ns in items:
            t = time.perf_counter()
            writer.write(key, payload, log_ns)
            if key.endswith(camera_key_suffix):
                write_ms.append((time.perf_counter() - t) * 1e3)
        stats = writer.close()
        elapsed = time.perf_counter() - start
        file_mb = os.path.getsize(path) / 1e6

        paced = [it for it in items if it[2] - items[0][2] <= args.paced_seconds * 1e9]
        paced_frames = sum(1 for k, _, _ in paced if k.endswith(camera_key_suffix))
        lag_ms = []
        writer = RunWriter(os.path.join(tmp, "paced.mcap"), params)
        t_start, log0 = time.perf_counter(), paced[0][2]
        for key, payload, log_ns in paced:
            due = t_start + (log_ns - log0) / 1e9
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            writer.write(key, payload, log_ns)
            lag_ms.append((time.perf_counter() - due) * 1e3)
        paced_stats = writer.close()

    w = np.array(write_ms)
    result = {
        "machine": machine_line(),
        "encoding": args.encoding,
        "compression": args.compression,
        "camera": args.camera,
        "file_mb_per_min": file_mb / span_s * 60 if span_s > 0 else None,
        "frames": n_frames,
        "raw_mb": raw_bytes / 1e6,
        "file_mb": file_mb,
        "mb_per_s": raw_bytes / 1e6 / elapsed,
        "frames_per_s": n_frames / elapsed,
        **median_p95("frame_write_ms", w),
        "frame_write_ms_max": float(w.max()),
        "unpaced_view_dropped": stats.view_dropped,
        "paced_frames": paced_frames,
        "paced_raw_written": sum(paced_stats.raw_messages.values()),
        "paced_offered": len(paced),
        "paced_view_dropped": paced_stats.view_dropped,
        **median_p95("paced_lag_ms", lag_ms),
    }
    print(f"machine: {result['machine']}")
    print(
        f"unpaced: {n_frames} {args.encoding} 856x480 frames + other keys, camera "
        f"{args.camera}, {result['raw_mb']:.1f} MB offered -> {file_mb:.1f} MB file "
        f"({args.compression}; {result['file_mb_per_min']:.1f} MB per minute of stream)"
    )
    print(
        f"  throughput {result['mb_per_s']:.1f} MB/s, {result['frames_per_s']:.1f} frames/s; "
        f"write() of a frame: median {result['frame_write_ms_median']:.2f} ms, "
        f"p95 {result['frame_write_ms_p95']:.2f} ms, max {result['frame_write_ms_max']:.1f} ms "
        "(a chunk closing)"
    )
    print(
        f"paced 30 fps, {args.paced_seconds:.0f} s: {result['paced_raw_written']}/"
        f"{result['paced_offered']} raw messages written, "
        f"{result['paced_view_dropped']} viewing frames dropped; "
        f"lag median {result['paced_lag_ms_median']:.2f} ms, "
        f"p95 {result['paced_lag_ms_p95']:.2f} ms"
    )
    if args.json:
        print(json.dumps(result))
    return 0


def _as_bridge(items: list[tuple[str, bytes, int]], suffix: str) -> list[tuple[str, bytes, int]]:
    """The run as the bebop bridge publishes it: each frame's H.264 unit on ``camera/video``,
    then the frame the bridge's decoder made of it."""
    import schemas
    from helipad.h264 import H264Decoder, H264Encoder
    from schemas import CameraImage
    from schemas.messages import CameraVideo
    from services.bebop_bridge.video import split_annexb

    encoder, decoder, out = None, H264Decoder(), []
    for key, payload, log_ns in items:
        if not key.endswith(suffix):
            out.append((key, payload, log_ns))
            continue
        frame = schemas.decode(payload, CameraImage)
        if encoder is None:
            encoder = H264Encoder(frame.width_px, frame.height_px)
            decoder = H264Decoder(color=frame.encoding == "bgr8")
        unit = encoder.encode(frame.to_array())
        images = decoder.decode(unit)
        keyframe = any(n[0] & 0x1F == 5 for n in split_annexb(unit))
        video = CameraVideo(frame.stamp_ns, frame.seq, "h264", keyframe, frame.encoding, unit)
        out.append((key.replace(suffix, "/camera/video"), schemas.encode(video), log_ns))
        if images:
            image = CameraImage.from_array(images[-1], frame.stamp_ns, frame.seq)
            out.append((key, schemas.encode(image), log_ns))
    return out
