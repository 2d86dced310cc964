"""``helipad bench e2e``: frame -> command latency, tracker drops and CPU, across processes.

Runs the whole system twice, each for ``--seconds`` of flight after take-off: on one
router, then split across an air and a ground router on loopback; with ``--split``,
split twice: over the mutual-TLS link, then over plain TCP (``--insecure``), each also
timing round trips across the link itself before take-off (the frame -> command loop
stays on board, so the link's cost shows mostly there). Latency is the bridge's own
measurement (frame capture stamp -> velocity command received by the bridge, one clock),
and frame available -> command (from the bridge's publishing of the frame: the on-board
software's share, without the simulator's render); drops are frames the tracker never
processed (gaps in its ``track`` seqs); CPU is each service process's user+system time
over the window, in percent of one core (psutil), and per frame the tracker tracked in
the window (its ``track`` messages): a loaded machine delivers fewer than 30 frames a
second, so the per-frame cost, times 30, is the figure at 30 fps. Printed, never
asserted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any, cast


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("e2e", help="end-to-end latency, drops and CPU per service (sim)")
    p.add_argument("--seconds", type=float, default=15.0, help="flight time measured per run")
    p.add_argument("--seed", type=int, default=0, help="sim trial seed")
    p.add_argument(
        "--split",
        action="store_true",
        help="split only, over mutual TLS and over plain TCP (--insecure) in the "
        "same run, plus the link's own round trip (64 B and 20 kB)",
    )
    p.add_argument(
        "--one-router", action="store_true", help="only the one-router run (not the split one)"
    )
    p.add_argument("--pings", type=int, default=200, help="--split: link round trips per size")
    p.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="--split: TLS/TCP pairs, the order swapped every pair (load drifts)",
    )
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _link_round_trips(air: str, ground: str, vehicle: str, size: int, count: int) -> list[float]:
    """Round trips across the link: air puts ``altitude``, a ground node answers on
    ``detection`` (the keys each side may send), timed in ms. Raw bytes of ``size``."""
    import threading

    import zenoh

    from services.common.zenoh_config import build_config

    def session(endpoint: str) -> zenoh.Session:
        return zenoh.open(
            build_config(mode="client", connect=[endpoint], multicast_scouting=False, env={})
        )

    ask, answer = f"helipad/{vehicle}/altitude", f"helipad/{vehicle}/detection"
    back = threading.Event()
    air_s, ground_s = session(air), session(ground)
    try:
        reply = ground_s.declare_publisher(answer)
        echo = ground_s.declare_subscriber(ask, lambda sample: reply.put(sample.payload))
        got = air_s.declare_subscriber(answer, lambda sample: back.set())
        pub = air_s.declare_publisher(ask)
        payload = bytes(size)
        deadline = time.monotonic() + 10.0
        while not back.is_set() and time.monotonic() < deadline:  # routes known both ways
            pub.put(payload)
            back.wait(0.1)
        if not back.is_set():
            raise RuntimeError("no round trip across the link within 10 s")
        out = []
        for _ in range(count):
            back.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if back.wait(2.0):
                out.append(1000.0 * (time.perf_counter() - t0))
        for declared in (got, echo, pub, reply):
            declared.undeclare()
        return out
    finally:
        air_s.close()
        ground_s.close()


def _measure(
    split_run: bool, seconds: float, seed: int, tmp: Path, *, insecure: bool = False, pings: int = 0
) -> dict[str, Any]:
    import psutil

    from services.launch import (
        SERVICES,
        Observer,
        RunOptions,
        Stack,
        client_node,
        one_machine,
        split,
        wait_alive,
    )

    name = ("split-tcp" if insecure else "split") if split_run else "one"
    opts = RunOptions(
        seed=seed,
        stats_file=str(tmp / f"{name}-stats.json"),
        log_level="WARNING",
        insecure=insecure,
    )
    logs = tmp / f"{name}-logs"
    ctx = split(opts, logs) if split_run else one_machine(opts, logs)
    with ctx as started:
        stack, endpoint = started[0], started[1]
        link_ms: dict[str, Any] = {}
        with client_node(endpoint, "bench", opts.vehicle) as node:
            observer = Observer(node)
            wait_alive(node, SERVICES, stack)
            if split_run and pings > 0:  # on the ground, before take-off
                from services.benchutil import percentiles

                ground = cast("tuple[Stack, str, str]", started)[2]  # split's ground endpoint
                for size in (64, 20_000):
                    trips = _link_round_trips(endpoint, ground, "linkbench", size, pings)
                    link_ms[str(size)] = {**percentiles(trips, (50, 95, 99)), "n": len(trips)}
            observer.take_off(stack)
            procs = {p.name: psutil.Process(p.popen.pid) for p in stack.services}
            cpu0 = {n: sum(p.cpu_times()[:2]) for n, p in procs.items()}
            tracks0 = len(observer.poll().track_seqs)
            t0 = time.monotonic()
            observer.until_landed(stack, seconds)
            wall = time.monotonic() - t0
            used_s = {n: sum(p.cpu_times()[:2]) - cpu0[n] for n, p in procs.items()}
            tracks = len(observer.poll().track_seqs) - tracks0
            cpu = {n: round(100.0 * used / wall, 1) for n, used in used_s.items()}
            per_frame = {n: round(1e3 * used / max(tracks, 1), 3) for n, used in used_s.items()}
            dropped = observer.obs.dropped()
    stats = json.loads(Path(opts.stats_file or "").read_text(encoding="utf-8"))
    lat = stats["latency_ms"]
    avail = stats.get("latency_available_ms") or {}
    return {
        "latency_ms": {k: lat[k] for k in ("p50", "p95", "p99")},
        "n": lat["n"],
        "latency_available_ms": {k: avail.get(k) for k in ("p50", "p95", "p99", "n")},
        "dropped": dropped,
        "cpu_pct": cpu,
        "cpu_ms_per_frame": per_frame,
        "cpu_pct_at_30fps": {n: round(3.0 * ms, 1) for n, ms in per_frame.items()},
        "tracks": tracks,
        "window_s": round(wall, 1),
        "frames": stats["frames_published"],
        "link_rtt_ms": link_ms,
    }


def run(args: argparse.Namespace) -> int:
    from services.cli.commands.bench import machine_line

    if not args.seconds > 0:
        print("helipad bench e2e: --seconds must be positive")
        return 2
    if args.split:
        return _run_split(args, machine_line())
    with tempfile.TemporaryDirectory(prefix="helipad-e2e-") as tmp:
        one = _measure(False, args.seconds, args.seed, Path(tmp))
        two = None if args.one_router else _measure(True, args.seconds, args.seed, Path(tmp))
    print(f"machine: {machine_line()}")
    shown = [("one router", one)] + ([] if two is None else [("split air/ground", two)])
    for label, r in shown:
        lat = r["latency_ms"]
        print(
            f"{label}: latency frame->command p50 {lat['p50']} ms  p95 {lat['p95']} ms  "
            f"p99 {lat['p99']} ms  ({r['n']} commands, {r['window_s']} s, {r['frames']} frames)"
        )
        print(_available_line(r))
        print(f"  frames dropped by the tracker: {r['dropped']}")
        print("  cpu % of one core: " + ", ".join(f"{k} {v}" for k, v in r["cpu_pct"].items()))
        print(
            f"  cpu ms per tracked frame ({r['tracks']} tracks): "
            + ", ".join(f"{k} {v}" for k, v in r["cpu_ms_per_frame"].items())
        )
        at30 = r["cpu_pct_at_30fps"]
        print(
            "  cpu % of one core at 30 fps: "
            + ", ".join(f"{k} {v}" for k, v in at30.items())
            + f"; tracker + ibvs {round(at30.get('tracker', 0.0) + at30.get('ibvs', 0.0), 1)}"
        )
    if args.json:
        out: dict[str, Any] = {"seconds": args.seconds}
        for prefix, run in (("", one), ("split_", two)):
            if run is not None:
                for field in (
                    "latency_ms",
                    "latency_available_ms",
                    "dropped",
                    "cpu_pct",
                    "cpu_pct_at_30fps",
                ):
                    out[prefix + field] = run[field]
        print(json.dumps(out))
    return 0


def _available_line(r: dict[str, Any]) -> str:
    """The on-board share: from the frame's publishing by the bridge, render excluded."""
    a = r["latency_available_ms"]
    return (
        f"  frame available->command p50 {a['p50']} ms  p95 {a['p95']} ms  p99 {a['p99']} ms  "
        f"({a['n']} commands)"
    )


def _run_split(args: argparse.Namespace, machine: str) -> int:
    """Split over mutual TLS and over plain TCP in the same run (pairs, order swapped)."""
    if args.pings < 1 or args.repeat < 1:
        print("helipad bench e2e: --pings and --repeat must be >= 1")
        return 2
    runs: list[tuple[str, dict[str, Any]]] = []
    with tempfile.TemporaryDirectory(prefix="helipad-e2e-") as tmp:
        for i in range(args.repeat):
            for insecure in (False, True) if i % 2 == 0 else (True, False):
                r = _measure(
                    True,
                    args.seconds,
                    args.seed,
                    Path(tmp) / f"{i}",
                    insecure=insecure,
                    pings=args.pings,
                )
                runs.append(("tcp" if insecure else "tls", r))
    print(f"machine: {machine}")
    for label, r in runs:
        lat = r["latency_ms"]
        name = "plain TCP link" if label == "tcp" else "mutual TLS link"
        print(
            f"split, {name}: latency frame->command p50 {lat['p50']} ms  p95 {lat['p95']} ms  "
            f"p99 {lat['p99']} ms  ({r['n']} commands, {r['window_s']} s, {r['frames']} frames, "
            f"{r['dropped']} dropped)"
        )
        print(_available_line(r))
        for size, rt in r["link_rtt_ms"].items():
            print(
                f"  link round trip {size} B: p50 {rt['p50']:.3f} ms  p95 {rt['p95']:.3f} ms  "
                f"p99 {rt['p99']:.3f} ms  (n {rt['n']})"
            )
    import statistics

    def median_of(label: str, pick: Any) -> float:
        return statistics.median(pick(r) for lab, r in runs if lab == label)

    d50 = median_of("tls", lambda r: r["latency_ms"]["p50"]) - median_of(
        "tcp", lambda r: r["latency_ms"]["p50"]
    )
    d50_available = median_of("tls", lambda r: r["latency_available_ms"]["p50"]) - median_of(
        "tcp", lambda r: r["latency_available_ms"]["p50"]
    )
    rtt = {
        size: median_of("tls", lambda r, s=size: r["link_rtt_ms"][s]["p50"])
        - median_of("tcp", lambda r, s=size: r["link_rtt_ms"][s]["p50"])
        for size in runs[0][1]["link_rtt_ms"]
    }
    print(
        f"TLS - TCP at p50 (median over runs): frame->command {d50:.3f} ms, frame "
        f"available->command {d50_available:.3f} ms; link round trip "
        + ", ".join(f"{size} B {d:.3f} ms" for size, d in rtt.items())
    )
    if args.json:
        out = [{"link": lab, **r} for lab, r in runs]
        print(json.dumps({"seconds": args.seconds, "runs": out}))
    return 0
