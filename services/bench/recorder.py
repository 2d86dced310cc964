"""``helipad bench recorder``: how fast the run writer takes a 30 fps run.

Feeds ``RunWriter`` (writing a real file in a temporary directory) with a
synthetic landing (``services.mcaptools.synthetic``: 856x480 frames at 30 fps
plus every other key). Two passes:

* unpaced: as fast as it goes - raw MB/s and frames/s, and the cost of one
  ``write()`` of a camera frame (the receive path), median and p95;
* paced at the real 30 fps: viewing frames dropped (JPEG queue full) and the
  writer's lag behind the stream, which must stay near zero.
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
    p.add_argument("--json", action="store_true", help="end with one JSON line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.mcaptools.synthetic import SyntheticRun, synthetic_run
    from services.mcaptools.writer import RunWriter, WriterParams

    camera_key_suffix = "/camera/image"
    items = list(synthetic_run(SyntheticRun(duration_s=args.seconds, encoding=args.encoding)))
    n_frames = sum(1 for k, _, _ in items if k.endswith(camera_key_suffix))
    raw_bytes = sum(len(p) for _, p, _ in items)
    params = WriterParams(compression=args.compression)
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
        f"unpaced: {n_frames} {args.encoding} 856x480 frames + other keys, "
        f"{result['raw_mb']:.1f} MB raw -> {file_mb:.1f} MB file ({args.compression})"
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
