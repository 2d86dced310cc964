"""``helipad bench mavlink``: landings against the fake PX4 autopilot, both modes, with rates.

One router with the tracker, detector and ibvs as processes; per trial a fresh
``FakeAutopilot`` (in process, so its simulator's ground truth gives the touchdown error)
with the drone's start drawn from the trial's seed, and a fresh bridge
(``MavlinkBackend``) in a thread. Per mode it prints: success (landed, centre within
``helipad.evaluate.POS_TOL_M`` of the pad), touchdown error p50/p95, flight time, and the
intervals between consecutive setpoints (velocity mode) or LANDING_TARGETs (target mode)
as the fake received them and as the backend sent them (median, p95, over every trial's
flight). Printed, never
asserted.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import random
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from helipad.stats import percentiles


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mavlink", help="landings against the fake PX4 autopilot (both modes)")
    p.add_argument("--mode", choices=["velocity", "target", "both"], default="both")
    p.add_argument("--trials", type=int, default=10, help="landings per mode (default 10)")
    p.add_argument("--seed", type=int, default=0, help="trial i uses seed SEED + i")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per landing")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _intervals(times: list[float]) -> list[float]:
    return [b - a for a, b in itertools.pairwise(times) if b - a < 1.0]


def _trial(
    mode: str, seed: int, endpoint: str, stack: Any, timeout_s: float, vehicle: str
) -> dict[str, Any]:
    from helipad.geometry import PadPose
    from services.bebop_bridge.mavlink import MavlinkBackend, MavlinkOptions
    from services.bebop_bridge.service import Bridge, BridgeSettings
    from services.common.procs import free_tcp_port
    from services.fake_autopilot import FakeAutopilot, FakeAutopilotConfig
    from services.fake_bebop.drone import Scene
    from services.launch import Observer, client_node, wait_alive

    rng = random.Random(seed)
    scene = Scene(
        start_xy_m=(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)),
        start_yaw_rad=rng.uniform(-0.6, 0.6),
        pad=PadPose(0.0, 0.0, 0.0),
        seed=seed,
    )
    mport, vport = free_tcp_port(), free_tcp_port()
    opts = MavlinkOptions(
        connect=f"udp:127.0.0.1:{mport}", mode=mode, camera=f"rtp://127.0.0.1:{vport}"
    )
    backend = MavlinkBackend(opts)
    settings = BridgeSettings(
        vehicle=vehicle, backend="mavlink", mavlink_mode=mode, log_level="WARNING"
    )
    config = FakeAutopilotConfig(
        connect=f"udpout:127.0.0.1:{mport}", video_to=f"127.0.0.1:{vport}", scene=scene
    )
    with (
        client_node(endpoint, "bebop_bridge", vehicle) as bridge_node,
        client_node(endpoint, "bench", vehicle) as node,
    ):
        bridge = Bridge(bridge_node, settings, backend)
        thread = threading.Thread(target=bridge.run, name="bridge", daemon=True)
        thread.start()
        with FakeAutopilot(config) as fake:
            try:
                observer = Observer(node)
                wait_alive(node, ["bebop_bridge", "tracker", "detector", "ibvs"], stack)
                t0 = time.monotonic()
                observer.take_off(stack)
                landed = observer.until_landed(stack, timeout_s)
                flight_s = time.monotonic() - t0
            finally:
                bridge_node.request_stop("trial over")
                thread.join(10.0)
            world = fake.vehicle.sim.world
            drone, pad = world.drone.state, world.pad_pose()
            err = math.hypot(drone.position_m[0] - pad.x_m, drone.position_m[1] - pad.y_m)
            return {
                "seed": seed,
                "landed": bool(landed and drone.flying_state == "landed"),
                "pos_err_m": round(err, 4),
                "time_s": round(flight_s, 2),
                "setpoint_intervals_s": _intervals(list(fake.setpoint_times)),
                "target_intervals_s": _intervals(list(fake.target_times)),
                "sent_intervals_s": list(
                    backend.setpoint_sent_s if mode == "velocity" else backend.target_sent_s
                ),
                "failsafes": [r for _, r in fake.vehicle.events.failsafes],
                "modes": [m for _, m in fake.vehicle.events.modes],
            }


def _median_p95(samples: Any) -> dict[str, float | None]:
    p50, p95 = percentiles(samples, ndigits=2).values()
    return {"median": p50, "p95": p95}


def _summary(mode: str, trials: list[dict[str, Any]]) -> dict[str, Any]:
    from helipad.evaluate import POS_TOL_M

    errs = np.array([t["pos_err_m"] for t in trials if t["landed"]])
    ok = sum(1 for t in trials if t["landed"] and t["pos_err_m"] <= POS_TOL_M)
    key = "setpoint_intervals_s" if mode == "velocity" else "target_intervals_s"
    gaps = np.array([g for t in trials for g in t[key]]) * 1e3
    sent = np.array([g for t in trials for g in t["sent_intervals_s"]]) * 1e3
    return {
        "mode": mode,
        "trials": len(trials),
        "landed": sum(t["landed"] for t in trials),
        "success": ok,
        "success_rate": round(ok / max(1, len(trials)), 3),
        "pos_err_m": percentiles(errs, ndigits=4),
        "time_s_median": round(float(np.median([t["time_s"] for t in trials])), 2),
        "stream_interval_ms": {
            "n": int(gaps.size),
            "covered_s": round(float(gaps.sum()) / 1e3, 1),
            **_median_p95(gaps),
        },
        "sent_interval_ms": {"n": int(sent.size), **_median_p95(sent)},
        "failures": [
            {k: t[k] for k in ("seed", "landed", "pos_err_m", "failsafes")}
            for t in trials
            if not (t["landed"] and t["pos_err_m"] <= POS_TOL_M)
        ],
    }


def run(args: argparse.Namespace) -> int:
    from services.launch import RunOptions, Stack, service_specs

    if args.trials < 1 or args.timeout <= 0:
        print("helipad bench mavlink: --trials and --timeout must be positive", file=sys.stderr)
        return 2
    modes = ["velocity", "target"] if args.mode == "both" else [args.mode]
    vehicle = "mavbench"
    out = []
    with tempfile.TemporaryDirectory(prefix="helipad-bench-mavlink-") as tmp:
        opts = RunOptions(vehicle=vehicle, backend="mavlink", log_level="WARNING")
        with Stack(Path(tmp) / "logs") as stack:
            endpoint = stack.start_router("router")
            for spec in service_specs(opts):
                if spec.name != "bebop_bridge":
                    stack.start_service(spec, endpoint)
            for mode in modes:
                trials = []
                for i in range(args.trials):
                    t = _trial(mode, args.seed + i, endpoint, stack, args.timeout, vehicle)
                    trials.append(t)
                    print(
                        f"{mode} trial {i}: landed {t['landed']} error {t['pos_err_m']} m "
                        f"in {t['time_s']} s",
                        file=sys.stderr,
                        flush=True,
                    )
                s = _summary(mode, trials)
                out.append(s)
                print(
                    f"{mode}: success {s['success']}/{s['trials']} (landed {s['landed']}), "
                    f"touchdown error p50 {s['pos_err_m']['p50']} p95 {s['pos_err_m']['p95']} "
                    f"m, stream interval median {s['stream_interval_ms']['median']} p95 "
                    f"{s['stream_interval_ms']['p95']} ms over "
                    f"{s['stream_interval_ms']['covered_s']} s"
                )
    if args.json:
        print(json.dumps(out, sort_keys=True))
    return 0
