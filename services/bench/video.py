"""``helipad bench video``: the Bebop video path, fake drone to decoded frame.

A fake Bebop (in this process, on loopback) renders its nadir camera at
30 fps, encodes it with libx264 (ultrafast, zerolatency) and sends RTP; a
``VideoReceiver`` depacketises and decodes it. Per frame it reports:

* arrival -> decoded: last RTP packet of the frame received -> frame decoded
  (what the receiver adds);
* capture -> decoded: the fake's capture instant (its RTP timestamp, same
  clock) -> decoded (render done, encode, send, receive, decode).

Prints median and p95 in milliseconds and the frame rate, the machine named,
and with ``--json`` a last line of JSON. Never asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from services.benchutil import percentiles


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("video", help="fake Bebop H.264/RTP -> decoded frame latency")
    p.add_argument("--seconds", type=float, default=5.0, help="how long to stream (default 5)")
    p.add_argument("--test-pattern", action="store_true", help="stream a pattern, not renders")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _stats_ms(values_ns: list[int]) -> dict[str, float]:
    p50, p95 = percentiles(np.asarray(values_ns, dtype=np.float64) / 1e6).values()
    return {"median_ms": p50, "p95_ms": p95}


def capture_ns(rtp_timestamp: int, arrival_ns: int) -> int:
    """The sender's capture time from a 90 kHz RTP timestamp on the receiver's clock.

    Both run on one monotonic clock here; the 32-bit timestamp wraps every
    ~13 h, so it is unwrapped against the arrival time.
    """
    arrival_ticks = arrival_ns * 90_000 // 1_000_000_000
    behind_ticks = (arrival_ticks - rtp_timestamp) & 0xFFFFFFFF
    return arrival_ns - behind_ticks * 1_000_000_000 // 90_000


def run(args: argparse.Namespace) -> int:
    from services.bebop_bridge.arsdk.client import BebopClient, ClientConfig
    from services.bebop_bridge.video import VideoFrame, VideoReceiver
    from services.cli.commands.bench import machine_line
    from services.fake_bebop import FakeBebop, FakeConfig

    if not args.seconds > 0:
        print("--seconds must be positive")
        return 2
    frames: list[VideoFrame] = []
    with (
        FakeBebop(FakeConfig(render=not args.test_pattern)) as fake,
        VideoReceiver(0, on_frame=frames.append) as video,
        BebopClient(
            ClientConfig(
                host="127.0.0.1", discovery_port=fake.discovery_port, video_stream_port=video.port
            )
        ) as client,
    ):
        client.video_enable(True).wait(2.0)
        client.takeoff().wait(2.0)
        time.sleep(1.0)  # first IDR, climb under way
        start = len(frames)
        t0 = time.monotonic()
        time.sleep(args.seconds)
        elapsed_s = time.monotonic() - t0
        sample = frames[start:]
        stats = video.depacketizer.stats
    if not sample:
        print("no frame decoded")
        return 1
    decode = [f.decoded_ns - f.arrival_ns for f in sample]
    spread = [f.arrival_ns - f.first_arrival_ns for f in sample]
    e2e = [f.decoded_ns - capture_ns(f.rtp_timestamp, f.arrival_ns) for f in sample]
    results: dict[str, Any] = {
        "machine": machine_line(),
        "frames": len(sample),
        "fps": len(sample) / elapsed_s,
        "shape": list(sample[0].image.shape),
        "arrival_to_decoded": _stats_ms(decode),
        "first_to_last_packet": _stats_ms(spread),
        "capture_to_decoded": _stats_ms(e2e),
        "lost_packets": stats.lost_packets,
        "units_dropped": stats.units_dropped,
    }
    print(machine_line())
    print(
        f"{len(sample)} frames {sample[0].image.shape[1]}x{sample[0].image.shape[0]} "
        f"at {results['fps']:.1f} fps, {stats.lost_packets} packets lost"
    )
    for label in ("arrival_to_decoded", "first_to_last_packet", "capture_to_decoded"):
        s = results[label]
        print(f"{label:<22} median {s['median_ms']:7.2f} ms   p95 {s['p95_ms']:7.2f} ms")
    if args.json:
        print(json.dumps(results))
    return 0
