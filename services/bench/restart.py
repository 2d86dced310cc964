"""``helipad bench restart``: crash -> back alive of a SIGKILLed service, warm and cold.

One machine, the whole system up (the sim bridge streaming frames, on the ground). The
tracker, ibvs and detector are SIGKILLed in turn, ``--kills`` times each, under the
supervisor with warm standbys, then ``--cold`` times each with standbys off (the
reference: a plain restart) in the same run. Each time is from the SIGKILL to the
service's new liveliness token seen by an in-process node (which is when the others
hear it again). The crash-loop rule is off here (the kills are deliberate and come
faster than it allows); between kills the bench waits for the new standby to be
imported. Printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("restart", help="SIGKILL -> back alive of tracker, ibvs, detector")
    p.add_argument("--kills", type=int, default=10, help="warm kills per service")
    p.add_argument("--cold", type=int, default=3, help="cold kills per service (reference)")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.benchutil import percentiles
    from services.cli.commands.bench import machine_line
    from services.launch import RESTARTABLE, CrashLoop, RunOptions, Supervisor, one_machine

    print(f"machine: {machine_line()}", flush=True)
    results: dict[str, dict[str, list[float]]] = {"warm": {}, "cold": {}}
    opts = RunOptions()
    with tempfile.TemporaryDirectory(prefix="helipad-restart-") as tmp:
        for mode, kills in (("warm", args.kills), ("cold", args.cold)):
            if kills <= 0:
                continue
            with one_machine(opts, Path(tmp) / mode) as (stack, endpoint):
                never = CrashLoop(count=10**9, window_s=1.0)
                supervisor = Supervisor(stack, loop=never, warm=mode == "warm")
                times = _kill_in_turn(stack, endpoint, opts.vehicle, supervisor, kills)
            results[mode] = times
            for name in RESTARTABLE:
                print(f"  {mode} {name}: {[round(t, 3) for t in times[name]]}", flush=True)
    print()
    print("| restart | service | kills | median | p95 | max |")
    print("|---|---|---|---|---|---|")
    summary: dict[str, Any] = {}
    for mode, by_service in results.items():
        every = [t for ts in by_service.values() for t in ts]
        for name, ts in [*by_service.items(), ("all", every)]:
            if not ts:
                continue
            q = percentiles(ts, (50, 95))
            summary[f"{mode}/{name}"] = {"n": len(ts), **q, "max": max(ts)}
            print(
                f"| {mode} | {name} | {len(ts)} | {q['p50']:.3f} s | {q['p95']:.3f} s | "
                f"{max(ts):.3f} s |"
            )
    warm, cold = summary.get("warm/all"), summary.get("cold/all")
    if warm and cold:
        print(
            f"\nwarm / cold at the median: {warm['p50'] / cold['p50']:.3f} "
            f"({warm['p50']:.3f} s vs {cold['p50']:.3f} s)"
        )
    if args.json:
        print(json.dumps(summary))
    return 0


def _kill_in_turn(
    stack: Any, endpoint: str, vehicle: str, supervisor: Any, kills: int
) -> dict[str, list[float]]:
    from services.launch import RESTARTABLE, SERVICES, client_node, wait_alive

    times: dict[str, list[float]] = {name: [] for name in RESTARTABLE}
    with client_node(endpoint, "bench-restart", vehicle) as node:
        wait_alive(node, SERVICES, stack)
        watches = {name: node.watch_alive(name) for name in RESTARTABLE}
        observer = _Sender(node)
        for _ in range(kills):
            for name in RESTARTABLE:
                _wait_standby_ready(stack, name)
                proc = stack.find(name).popen
                killed_at = time.monotonic()
                proc.send_signal(signal.SIGKILL)
                proc.wait(5)
                gone = False
                deadline = killed_at + 60
                while time.monotonic() < deadline:
                    supervisor.tick(observer)
                    if not watches[name].alive:
                        gone = True
                    elif gone:
                        times[name].append(time.monotonic() - killed_at)
                        break
                    time.sleep(0.005)
    return times


class _Sender:
    """What ``Supervisor.tick`` needs of an observer: its node (to log, to land on a loop)."""

    def __init__(self, node: Any) -> None:
        self.node = node


def _wait_standby_ready(stack: Any, name: str, timeout_s: float = 60.0) -> None:
    """Until ``name``'s standby is imported and waiting; cold (no standby): a settling second."""
    if name not in stack.standbys:
        time.sleep(1.0)
        return
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stack.standby_ready(name):
        time.sleep(0.1)
    time.sleep(0.3)
