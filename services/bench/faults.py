"""``helipad bench faults``: one simulated landing per fault, and the table of what it did.

Link rows fly split over mutual TLS, the link through ``LinkRelay``: none (the
reference, the same relay without a fault), 200 ms delay,
200 ms delay with 0-100 ms jitter, a 2 Mbit/s cap (all three for the whole flight), a
3 s stall and a connection reset (both 1 s after take-off, while searching: the link
carries search frames then). Process rows fly on one machine under ``helipad up``'s
supervisor (warm standbys), first with nothing killed (their reference), then SIGKILL
the tracker, ibvs or detector during the
search (0.3 s after take-off, nothing tracked yet), servoing (10 frames tracked, above
1.5 m) and the final approach (tracking, below 1.0 m).

Per row: landed or not, touchdown error (sim truth), the longest gap between velocity
commands reaching the bridge's key, from the first to ``cmd/land`` (the bridge's
watchdog hovers after 300 ms; after ``cmd/land`` it descends without them), hover
trips of the watchdog, commands the bridge rejected, frames the tracker lost (gaps in
its seqs), the bridge's frame -> command latency over the flight, and for kills the
time from the SIGKILL until the service's liveliness token is back. Printed, never
asserted.
"""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

LINK_FAULTS = (
    "none (reference)",
    "delay 200 ms",
    "delay 200 ms + jitter 0-100 ms",
    "cap 2 Mbit/s",
    "stall 3 s",
    "reset",
)
KILL_PHASES = ("search", "servoing", "approach")
KILLED = ("tracker", "ibvs", "detector")
#: A search kill comes this long after take-off (a pad in view is tracked within ~1 s).
SEARCH_KILL_S = 0.3
#: The kill rows' reference: the same landing under the supervisor, nothing killed.
NO_KILL = "nothing"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("faults", help="one landing per link fault and per SIGKILL: the table")
    p.add_argument("--only", choices=("link", "kill"), help="only the link or the kill rows")
    p.add_argument("--seed", type=int, default=10, help="sim seed of the first row (+1 per row)")
    p.add_argument("--timeout", type=float, default=120.0, help="longest flight, s")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


@dataclass
class Row:
    """What one faulted landing did."""

    fault: str
    when: str
    landed: bool
    pos_err_cm: float | None
    longest_gap_s: float | None
    watchdog_trips: int | None
    rejected: int | None
    frames_lost: int
    latency_ms: tuple[float, float] | None = None  # the bridge's frame -> command p50, p95
    back_s: float | None = None
    z_m: float | None = None


def run(args: argparse.Namespace) -> int:
    from services.cli.commands.bench import machine_line

    rows: list[Row] = []
    seed = args.seed
    plan: list[tuple[str, str]] = []
    if args.only in (None, "link"):
        plan += [("link", f) for f in LINK_FAULTS]
    if args.only in (None, "kill"):
        plan += [(NO_KILL, "reference")]
        plan += [(name, phase) for phase in KILL_PHASES for name in KILLED]
    print(f"machine: {machine_line()}", flush=True)
    for kind, what in plan:
        with tempfile.TemporaryDirectory(prefix="helipad-faults-") as tmp:
            if kind == "link":
                row = fly_link_fault(what, seed, Path(tmp), args.timeout)
            else:
                row = fly_kill(kind, what, seed, Path(tmp), args.timeout)
        rows.append(row)
        print(f"  {format_row(row)}", flush=True)
        seed += 1
    print()
    print(format_table(rows))
    if args.json:
        print(json.dumps([asdict(r) for r in rows]))
    return 0


def format_row(r: Row) -> str:
    return " | ".join(_cells(r))


def _cells(r: Row) -> list[str]:
    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    when = r.when if r.z_m is None else f"{r.when} (z {r.z_m:.2f} m)"
    back = "-" if r.back_s is None else f"{r.back_s:.3f} s"
    if r.z_m is not None and r.back_s is None:
        back = "after the touchdown"
    return [
        r.fault,
        when,
        "landed" if r.landed else "not landed",
        num(r.pos_err_cm, ".1f") + " cm",
        num(r.longest_gap_s, ".2f") + " s",
        "-" if r.watchdog_trips is None else str(r.watchdog_trips),
        "-" if r.rejected is None else str(r.rejected),
        str(r.frames_lost),
        "-" if r.latency_ms is None else f"{r.latency_ms[0]:.0f} / {r.latency_ms[1]:.0f} ms",
        back,
    ]


HEADER = (
    "fault",
    "when",
    "outcome",
    "touchdown error",
    "longest gap without a command",
    "watchdog hovers (flight)",
    "rejected",
    "frames lost",
    "loop latency p50 / p95",
    "back alive after",
)


def format_table(rows: list[Row]) -> str:
    """A Markdown table of the rows."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(_cells(r)) + " |" for r in rows]
    return "\n".join(lines)


class _Watch:
    """Velocity-command gaps and the watchdog's trips, from an in-process node."""

    def __init__(self, node: Any) -> None:
        from schemas.keys import key_expr

        self.node = node
        self._cmds = node.subscribe_raw(key_expr("cmd/velocity", node.vehicle), depth=4096)
        self._land = node.subscribe_raw(key_expr("cmd/land", node.vehicle), depth=16)
        self.last_ns: int | None = None
        self.land_ns: int | None = None
        self.longest_gap_s = 0.0

    def poll(self) -> None:
        for sample in self._land.drain():
            self.land_ns = self.land_ns or sample.received_ns
        for sample in self._cmds.drain():
            if self.land_ns is not None and sample.received_ns > self.land_ns:
                continue  # landing: the bridge descends without velocity commands
            if self.last_ns is not None:
                gap = (sample.received_ns - self.last_ns) / 1e9
                self.longest_gap_s = max(self.longest_gap_s, gap)
            self.last_ns = sample.received_ns


def _fly(
    stack: Any,
    endpoint: str,
    vehicle: str,
    names: tuple[str, ...],
    timeout_s: float,
    on_tick: Callable[[Any, _Watch], None],
    supervisor: Any = None,
) -> tuple[bool, Any, _Watch]:
    from services.launch import Observer, client_node, wait_alive

    with client_node(endpoint, "bench-faults", vehicle) as node:
        observer = Observer(node)
        watch = _Watch(node)
        wait_alive(node, names, stack)
        if supervisor is not None:
            _wait_standbys(stack)
        observer.take_off(stack)

        def tick(obs: Any) -> None:
            watch.poll()
            on_tick(obs, watch)
            if supervisor is not None:
                supervisor.tick(obs)

        landed = observer.until_landed(stack, timeout_s, on_tick=tick)
        observer.wait_status(lambda s: s.flying_state == "landed", 2.0)
        watch.poll()
    return landed, observer, watch


def _wait_standbys(stack: Any, timeout_s: float = 60.0) -> None:
    """Until every standby is imported and waiting (a kill then meets a warm one)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(map(stack.standby_ready, stack.standbys)):
        time.sleep(0.2)


def _row(fault: str, when: str, landed: bool, observer: Any, watch: _Watch) -> Row:
    from services.launch import truth_errors

    pos_err, _ = truth_errors(observer.obs.truth)
    status = observer.last_status
    return Row(
        fault=fault,
        when=when,
        landed=landed,
        pos_err_cm=None if pos_err is None else round(100 * pos_err, 1),
        longest_gap_s=round(watch.longest_gap_s, 3) if watch.last_ns else None,
        watchdog_trips=None if status is None else status.watchdog_trips,
        rejected=None if status is None else status.commands_rejected,
        frames_lost=observer.obs.dropped(),
        latency_ms=None
        if status is None or status.latency_count == 0
        else (status.latency_p50_ms, status.latency_p95_ms),
    )


def fly_link_fault(fault: str, seed: int, tmp: Path, timeout_s: float) -> Row:
    """One split landing over mutual TLS through the relay, under ``fault``."""
    from services.bench.linkrelay import LinkRelay
    from services.common.procs import free_tcp_port
    from services.launch import AIR_SERVICES, RunOptions, split

    link_port = free_tcp_port()
    opts = RunOptions(seed=seed, link_port=link_port)
    with (
        LinkRelay(link_port, seed=seed) as relay,
        split(opts, tmp / "logs", link_connect=f"tls/127.0.0.1:{relay.port}") as (stack, air, _),
    ):
        f = relay.faults
        if fault.startswith("delay 200 ms"):
            f.delay_s = 0.2
            f.jitter_s = 0.1 if "jitter" in fault else 0.0
        elif fault.startswith("cap"):
            f.rate_bps = 2e6
        state: dict[str, float] = {}

        def on_tick(obs: Any, watch: _Watch) -> None:
            t0 = state.setdefault("t0", time.monotonic())
            if time.monotonic() - t0 < 1.0 or "done" in state:
                return
            state["done"] = 1.0
            if fault == "stall 3 s":
                f.stall_until = time.monotonic() + 3.0
            elif fault == "reset":
                relay.reset()

        landed, observer, watch = _fly(
            stack, air, opts.vehicle, (*AIR_SERVICES, "detector"), timeout_s, on_tick
        )
        when = "whole flight" if fault[0] in "dcn" else "1 s after take-off (searching)"
    return _row(f"link: {fault}", when, landed, observer, watch)


def fly_kill(service: str, phase: str, seed: int, tmp: Path, timeout_s: float) -> Row:
    """One landing on one machine; ``service`` SIGKILLed once in ``phase``."""
    from services.launch import SERVICES, RunOptions, Supervisor, one_machine

    opts = RunOptions(seed=seed)
    with one_machine(opts, tmp / "logs") as (stack, endpoint):
        supervisor = Supervisor(stack)
        state: dict[str, Any] = {"tracked": 0}

        def due(obs: Any) -> bool:
            truth, track = obs.obs.truth, obs.last_track
            tracking = track is not None and track.status == "tracking"
            state["tracked"] = state["tracked"] + 1 if tracking else 0
            z = None if truth is None else truth.drone_z_m
            if phase == "search":
                t0 = state.setdefault("t0", time.monotonic())
                state["ever"] = state.get("ever") or tracking
                return time.monotonic() - t0 >= SEARCH_KILL_S and not state["ever"]
            if z is None:
                return False
            if phase == "servoing":
                return state["tracked"] >= 10 and z > 1.5
            return state["tracked"] >= 3 and z < 1.0

        def on_tick(obs: Any, watch: _Watch) -> None:
            # Declared at the first tick, so its current state is known by the kill.
            state.setdefault(
                "alive", obs.node.watch_alive(KILLED[0] if service == NO_KILL else service)
            )
            if "killed_at" in state:
                if "back_s" not in state:
                    alive = state["alive"].alive
                    if not alive:
                        state["gone"] = True
                    elif state.get("gone"):
                        state["back_s"] = time.monotonic() - state["killed_at"]
                return
            if service == NO_KILL or not due(obs):
                return
            truth = obs.obs.truth
            state["z"] = None if truth is None else truth.drone_z_m
            proc = stack.find(service).popen
            state["killed_at"] = time.monotonic()
            proc.send_signal(signal.SIGKILL)
            proc.wait(5)

        landed, observer, watch = _fly(
            stack, endpoint, opts.vehicle, SERVICES, timeout_s, on_tick, supervisor
        )
    fault = "no kill (supervised)" if service == NO_KILL else f"SIGKILL {service}"
    row = _row(fault, phase, landed, observer, watch)
    row.back_s = None if "back_s" not in state else round(state["back_s"], 3)
    row.z_m = state.get("z")
    if "killed_at" not in state and service != NO_KILL:
        row.when = f"{phase} (never reached: not killed)"
    return row
