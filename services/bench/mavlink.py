"""``helipad bench mavlink``: landings against the fake PX4 autopilot, both modes, with rates,
beside the bebop backend flown the same way.

One router with the tracker, detector and ibvs as processes; per trial a fresh fake in
process (so its simulator's ground truth gives the touchdown error) with the drone's start
drawn from the trial's seed, and a fresh bridge in a thread: ``MavlinkBackend`` against
``FakeAutopilot`` (modes ``velocity``, ``target``) or ``BebopBackend`` against
``FakeBebop`` (mode ``bebop``, the same scenes). Per mode it prints: success (landed,
centre within ``helipad.evaluate.POS_TOL_M`` of the pad), touchdown error p50/p95, flight
time, and the intervals between consecutive setpoints (velocity), LANDING_TARGETs (target)
or PCMDs (bebop) as the fake received them during the flight, and for the MAVLink modes
as the backend sent them (median, p95, over every trial). Printed, never asserted.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from helipad.stats import percentiles

#: ``--mode`` choices and the backends' modes each flies; ``both`` is the two MAVLink modes.
MODES = {
    "velocity": ["velocity"],
    "target": ["target"],
    "bebop": ["bebop"],
    "both": ["velocity", "target"],
    "all": ["velocity", "target", "bebop"],
}

#: What each mode's stream interval is the interval of.
STREAMS = {"velocity": "setpoint", "target": "LANDING_TARGET", "bebop": "PCMD"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "mavlink",
        help="landings against the fake PX4 autopilot (both modes), beside the fake Bebop",
    )
    p.add_argument(
        "--mode",
        choices=list(MODES),
        default="both",
        help="velocity or target: the mavlink backend in that mode; bebop: the bebop backend "
        "against the fake Bebop 2, the same scenes (stream interval: its PCMDs); both: "
        "velocity and target (default); all: the three",
    )
    p.add_argument("--trials", type=int, default=10, help="landings per mode (default 10)")
    p.add_argument("--seed", type=int, default=0, help="trial i uses seed SEED + i")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per landing")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _intervals(times: list[float]) -> list[float]:
    return [b - a for a, b in itertools.pairwise(times) if b - a < 1.0]


def _scene(seed: int) -> Any:
    """The trial's scene: the drone's start drawn from its seed, the pad at the origin."""
    from helipad.geometry import PadPose
    from services.fake_bebop.drone import Scene

    rng = random.Random(seed)
    return Scene(
        start_xy_m=(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)),
        start_yaw_rad=rng.uniform(-0.6, 0.6),
        pad=PadPose(0.0, 0.0, 0.0),
        seed=seed,
    )


def _land(node: Any, stack: Any, timeout_s: float) -> tuple[bool, float, float]:
    """Take off and wait for the touchdown: (landed, take-off time, flight seconds)."""
    from services.launch import Observer, wait_alive

    observer = Observer(node)
    wait_alive(node, ["bebop_bridge", "tracker", "detector", "ibvs"], stack)
    t0 = time.monotonic()
    observer.take_off(stack)
    landed = observer.until_landed(stack, timeout_s)
    return landed, t0, time.monotonic() - t0


def _outcome(seed: int, landed: bool, flight_s: float, world: Any) -> dict[str, Any]:
    drone, pad = world.drone.state, world.pad_pose()
    err = math.hypot(drone.position_m[0] - pad.x_m, drone.position_m[1] - pad.y_m)
    return {
        "seed": seed,
        "landed": bool(landed and drone.flying_state == "landed"),
        "pos_err_m": round(err, 4),
        "time_s": round(flight_s, 2),
    }


def _trial(
    mode: str, seed: int, endpoint: str, stack: Any, timeout_s: float, vehicle: str
) -> dict[str, Any]:
    if mode == "bebop":
        return _bebop_trial(seed, endpoint, stack, timeout_s, vehicle)
    from services.bebop_bridge.mavlink import MavlinkBackend, MavlinkOptions
    from services.bebop_bridge.service import BridgeSettings
    from services.common.procs import free_udp_port
    from services.fake_autopilot import FakeAutopilot, FakeAutopilotConfig
    from services.launch import bridge_in_thread

    mport, vport = free_udp_port(), free_udp_port()
    opts = MavlinkOptions(
        connect=f"udp:127.0.0.1:{mport}", mode=mode, camera=f"rtp://127.0.0.1:{vport}"
    )
    backend = MavlinkBackend(opts)
    settings = BridgeSettings(
        vehicle=vehicle, backend="mavlink", mavlink_mode=mode, log_level="WARNING"
    )
    config = FakeAutopilotConfig(
        connect=f"udpout:127.0.0.1:{mport}", video_to=f"127.0.0.1:{vport}", scene=_scene(seed)
    )
    # The bridge listens first; it stops before the fake (its stop asks the vehicle to hold).
    with (
        bridge_in_thread(endpoint, vehicle, backend, settings) as (node, _, stop),
        FakeAutopilot(config) as fake,
    ):
        try:
            landed, _, flight_s = _land(node, stack, timeout_s)
        finally:
            stop()
        times = fake.setpoint_times if mode == "velocity" else fake.target_times
        return {
            **_outcome(seed, landed, flight_s, fake.vehicle.sim.world),
            "stream_intervals_s": _intervals(list(times)),
            "sent_intervals_s": list(
                backend.setpoint_sent_s if mode == "velocity" else backend.target_sent_s
            ),
            "failsafes": [r for _, r in fake.vehicle.events.failsafes],
            "modes": [m for _, m in fake.vehicle.events.modes],
        }


def _bebop_trial(
    seed: int, endpoint: str, stack: Any, timeout_s: float, vehicle: str
) -> dict[str, Any]:
    """The same scene flown by the bebop backend against the fake Bebop 2 (ARSDK3 on
    loopback); its stream is the PCMDs the fake received during the flight."""
    from services.bebop_bridge.bebop import BebopBackend, BebopOptions
    from services.bebop_bridge.service import BridgeSettings
    from services.fake_bebop import FakeBebop, FakeConfig
    from services.launch import bridge_in_thread

    with FakeBebop(FakeConfig(scene=_scene(seed))) as fake:
        backend = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port))
        settings = BridgeSettings(vehicle=vehicle, backend="bebop", log_level="WARNING")
        with bridge_in_thread(endpoint, vehicle, backend, settings) as (node, _, stop):
            try:
                landed, t0, flight_s = _land(node, stack, timeout_s)
            finally:
                stop()
        flight = [p.t_s for p in fake.pcmds if t0 <= p.t_s <= t0 + flight_s]
        return {
            **_outcome(seed, landed, flight_s, fake.vehicle.world),
            "stream_intervals_s": _intervals(flight),
            "sent_intervals_s": [],  # the bebop backend keeps no send times of its own
            "failsafes": [],
            "modes": [],
        }


def _median_p95(samples: Any) -> dict[str, float | None]:
    p50, p95 = percentiles(samples, ndigits=2).values()
    return {"median": p50, "p95": p95}


def _summary(mode: str, trials: list[dict[str, Any]]) -> dict[str, Any]:
    from helipad.evaluate import POS_TOL_M

    errs = np.array([t["pos_err_m"] for t in trials if t["landed"]])
    ok = sum(1 for t in trials if t["landed"] and t["pos_err_m"] <= POS_TOL_M)
    gaps = np.array([g for t in trials for g in t["stream_intervals_s"]]) * 1e3
    sent = np.array([g for t in trials for g in t["sent_intervals_s"]]) * 1e3
    return {
        "mode": mode,
        "stream": STREAMS[mode],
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
    modes = MODES[args.mode]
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
                    f"m, {s['stream']} interval median {s['stream_interval_ms']['median']} p95 "
                    f"{s['stream_interval_ms']['p95']} ms over "
                    f"{s['stream_interval_ms']['covered_s']} s"
                )
    if args.json:
        print(json.dumps(out, sort_keys=True))
    return 0
