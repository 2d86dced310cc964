"""``helipad bench link``: which Zenoh transport for a lossy Wi-Fi link, TLS over TCP or QUIC.

Two sessions with the run's certificates (mutual TLS both ways): a ground one listens
on the link endpoint (``tls/`` or ``quic/``), an air one connects to it through a relay
that adds a one-way delay each way and loses packets: ``UdpRelay`` drops datagrams
(QUIC recovers them itself), ``LinkRelay`` delays a chunk hit by a lost segment by one
retransmission (what TCP does; its bytes cannot be dropped). Per condition, for
``--seconds``: the command path, ground -> air, 64 B at 20 Hz (an operator's command)
and the search-frame path, air -> ground, 20 kB at 5 Hz (congestion control DROP, as
``camera/search``); one-way latency on one clock (both sessions are in this process)
and what was delivered. Printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

CMD_BYTES, CMD_HZ = 64, 20.0
FRAME_BYTES, FRAME_HZ = 20_000, 5.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("link", help="TLS over TCP vs QUIC on a lossy, delayed link")
    p.add_argument("--seconds", type=float, default=20.0, help="measured time per condition")
    p.add_argument("--delay-ms", type=float, default=50.0, help="one-way delay each way")
    p.add_argument(
        "--loss", type=float, nargs="+", default=[0.0, 0.01, 0.05], help="loss probabilities"
    )
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.cli.commands.bench import machine_line
    from services.common import certs

    if not all(0.0 <= p < 1.0 for p in args.loss):
        print("helipad bench link: error: --loss values must be in [0, 1)")
        return 2
    print(f"machine: {machine_line()}", flush=True)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="helipad-link-") as tmp:
        run_certs = certs.make_run_certs(Path(tmp))
        for loss in args.loss:
            for transport in ("tls", "quic"):
                row = measure(transport, loss, args.delay_ms / 1e3, args.seconds, run_certs)
                rows.append(row)
                print(f"  {row}", flush=True)
    print()
    print(
        "| transport | loss | delay each way | command p50 / p95 / max | commands delivered "
        "| frame p50 / p95 | frames delivered |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        c, f = r["command_ms"], r["frame_ms"]
        print(
            f"| {r['transport']} | {100 * r['loss']:g} % | {r['delay_ms']:g} ms | "
            f"{_ms(c, 'p50')} / {_ms(c, 'p95')} / {_ms(c, 'max')} ms | "
            f"{r['commands_delivered']}/{r['commands_sent']} | "
            f"{_ms(f, 'p50')} / {_ms(f, 'p95')} ms | "
            f"{r['frames_delivered']}/{r['frames_sent']} |"
        )
    if args.json:
        print(json.dumps(rows))
    return 0


def _ms(q: dict[str, float] | None, key: str) -> str:
    return "-" if not q else f"{q[key]:.1f}"


def measure(
    transport: str, loss: float, delay_s: float, seconds: float, run_certs: Path
) -> dict[str, Any]:
    """One condition: a relay of the transport's kind, both paths for ``seconds``."""
    import zenoh

    from services.bench.linkrelay import LinkRelay, UdpRelay
    from services.benchutil import percentiles
    from services.common import certs
    from services.common.procs import free_tcp_port
    from services.common.zenoh_config import TlsFiles, build_config

    def tls(role: str) -> TlsFiles:
        f = certs.files(run_certs, role)
        return TlsFiles(str(f.cert), str(f.key), str(run_certs / "ca.pem"))

    port = free_tcp_port()
    relay: LinkRelay | UdpRelay = UdpRelay(port) if transport == "quic" else LinkRelay(port)
    relay.faults.delay_s, relay.faults.loss = delay_s, loss
    ground_conf = build_config(
        mode="peer",
        listen=[f"{transport}/127.0.0.1:{port}"],
        multicast_scouting=False,
        env={},
        tls=tls("ground"),
    )
    air_conf = build_config(
        mode="client",
        connect=[f"{transport}/127.0.0.1:{relay.port}"],
        multicast_scouting=False,
        env={},
        tls=tls("air"),
    )
    cmd_ms: list[float] = []
    frame_ms: list[float] = []
    lock = threading.Lock()

    def on(into: list[float]) -> Any:
        def callback(sample: Any) -> None:
            sent_ns = int.from_bytes(sample.payload.to_bytes()[:8], "big")
            with lock:
                into.append((time.monotonic_ns() - sent_ns) / 1e6)

        return callback

    sent = {"cmd": 0, "frame": 0}
    with relay, zenoh.open(ground_conf) as ground, zenoh.open(air_conf) as air:
        air.declare_subscriber("bench/cmd", on(cmd_ms))
        ground.declare_subscriber("bench/frame", on(frame_ms))
        cmd_pub = ground.declare_publisher(
            "bench/cmd", congestion_control=zenoh.CongestionControl.BLOCK
        )
        frame_pub = air.declare_publisher(
            "bench/frame", congestion_control=zenoh.CongestionControl.DROP
        )
        time.sleep(1.0)  # the subscriptions cross the link
        start = time.monotonic()
        next_cmd = next_frame = start
        while (now := time.monotonic()) < start + seconds:
            stamp = time.monotonic_ns().to_bytes(8, "big")
            if now >= next_cmd:
                cmd_pub.put(stamp + bytes(CMD_BYTES - 8))
                sent["cmd"] += 1
                next_cmd += 1.0 / CMD_HZ
            if now >= next_frame:
                frame_pub.put(stamp + bytes(FRAME_BYTES - 8))
                sent["frame"] += 1
                next_frame += 1.0 / FRAME_HZ
            time.sleep(max(0.0, min(next_cmd, next_frame) - time.monotonic()))
        time.sleep(2.0 + 4 * delay_s)  # what is still on its way arrives
    with lock:
        cmds, frames = list(cmd_ms), list(frame_ms)

    def stats(ms: list[float]) -> dict[str, float] | None:
        return {**percentiles(ms, (50, 95)), "max": max(ms)} if ms else None

    return {
        "transport": transport,
        "loss": loss,
        "delay_ms": 1e3 * delay_s,
        "command_ms": stats(cmds),
        "commands_sent": sent["cmd"],
        "commands_delivered": len(cmds),
        "frame_ms": stats(frames),
        "frames_sent": sent["frame"],
        "frames_delivered": len(frames),
    }
