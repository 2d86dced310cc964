"""``helipad bench recording``: what ``helipad up --record`` costs the landing loop.

Flies the same seeded sim landing (``helipad up``'s default scenario) in rounds; each
round is three runs: no recording, ``--record`` (raw frames) and ``--record
--record-video h264``, their order rotated every round so a drifting load is not
charged to one mode. The landing rather than a longer hover: it is the run whose
figures ``helipad up`` prints, a hover hold is not commanded by the ibvs (no latency
samples), and the recorder's load per second is the same in every phase; ``--seconds``
caps a run that has not landed.

Each run gives the bridge's frame capture -> command latency p50/p95/p99 (its stats
file), frame available -> command too when the bridge reports it
(``latency_available_ms``), the frames the bridge skipped (rendered too late to be
published), the frames the tracker dropped (gaps in its track seqs), the recording's
size per minute of its span, and the recorder's and the router's CPU over the flight
(percent of one core). The summary takes, per mode, the median over rounds of each
figure and of its difference against the run without recording of the same round.
Printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

#: The runs of a round: no recording, raw frames, H.264 encoded by the recorder.
MODES = ("none", "raw", "h264")
#: The figures of one run (``None``: not measured in that run), in table order.
LATENCY_FIELDS = ("p50_ms", "p95_ms", "p99_ms")
AVAILABLE_FIELDS = ("avail_p50_ms", "avail_p95_ms", "avail_p99_ms")
COUNT_FIELDS = ("skipped", "dropped")
FIELDS = (
    *LATENCY_FIELDS,
    *AVAILABLE_FIELDS,
    *COUNT_FIELDS,
    "mb_per_min",
    "recorder_cpu_pct",
    "router_cpu_pct",
    "commands",
)
Run = dict[str, float | None]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "recording", help="latency and skipped frames with and without --record (raw, h264)"
    )
    p.add_argument("--repeat", type=int, default=3, help="rounds (each: every mode once)")
    p.add_argument("--seconds", type=float, default=40.0, help="flight time cap per run")
    p.add_argument("--seed", type=int, default=0, help="sim trial seed (every run the same)")
    p.add_argument(
        "--modes",
        default=",".join(MODES),
        help=f"comma-separated subset of {','.join(MODES)} (differences need none)",
    )
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


# -- the summary (pure: tested on synthetic runs) ----------------------------------------


def round_order(index: int, modes: Sequence[str] = MODES) -> tuple[str, ...]:
    """The modes of round ``index``: ``modes`` rotated by ``index`` places."""
    k = index % len(modes) if modes else 0
    return (*modes[k:], *modes[:k])


def run_figures(
    stats: Mapping[str, Any],
    *,
    dropped: int,
    mb_per_min: float | None = None,
    cpu_pct: Mapping[str, float] | None = None,
) -> Run:
    """One run's figures from the bridge's stats file and what the bench saw itself.

    ``stats`` is the bridge's ``--stats-file`` JSON: ``latency_ms`` (capture ->
    command), ``latency_available_ms`` when the bridge reports it, ``frames_skipped``.
    """
    cpu = cpu_pct or {}
    lat = _mapping(stats.get("latency_ms"))
    avail = _mapping(stats.get("latency_available_ms"))
    out: Run = {f"p{q}_ms": _number(lat.get(f"p{q}")) for q in (50, 95, 99)}
    out.update({f"avail_p{q}_ms": _number(avail.get(f"p{q}")) for q in (50, 95, 99)})
    out["skipped"] = _number(stats.get("frames_skipped"))
    out["dropped"] = float(dropped)
    out["mb_per_min"] = mb_per_min
    out["recorder_cpu_pct"] = _number(cpu.get("recorder"))
    out["router_cpu_pct"] = _number(cpu.get("router"))
    out["commands"] = _number(lat.get("n"))
    return out


def summarise(rounds: Sequence[Mapping[str, Run]], base: str = "none") -> dict[str, Any]:
    """Per mode, the median over rounds of every figure and of its difference against
    ``base`` in the same round.

    Parameters
    ----------
    rounds : sequence of {mode: run figures}
        One mapping per round; a mode missing from a round, or a figure that is None,
        is left out of that figure's median.
    base : str
        The mode the differences are taken against (no recording).

    Returns
    -------
    dict
        ``{"rounds": n, "modes": [...], "median": {mode: {field: value}},
        "diff": {mode: {field: value}}}``, None where no round had the figure;
        ``diff`` has no entry for ``base`` itself.
    """
    modes: list[str] = []
    for r in rounds:
        modes += [m for m in r if m not in modes]
    median: dict[str, dict[str, float | None]] = {}
    diff: dict[str, dict[str, float | None]] = {}
    for mode in modes:
        runs = [r[mode] for r in rounds if mode in r]
        median[mode] = {f: _median([run.get(f) for run in runs]) for f in FIELDS}
        if mode == base:
            continue
        pairs = [(r[mode], r[base]) for r in rounds if mode in r and base in r]
        diff[mode] = {
            f: _median([_minus(run.get(f), ref.get(f)) for run, ref in pairs]) for f in FIELDS
        }
    return {"rounds": len(rounds), "modes": modes, "median": median, "diff": diff}


def table_lines(summary: Mapping[str, Any]) -> list[str]:
    """The summary as a printed table: per mode the medians, then the differences."""
    median, diff = summary["median"], summary["diff"]
    with_avail = any(median[m].get(f) is not None for m in median for f in AVAILABLE_FIELDS)
    head = f"{'mode':<6} {'capture->cmd p50/p95/p99 ms':<28}"
    if with_avail:
        head += f" {'available->cmd p50/p95/p99 ms':<30}"
    head += f" {'skipped':>8} {'dropped':>8} {'MB/min':>8} {'rec cpu%':>9} {'router%':>8}"
    lines = [f"median over {summary['rounds']} round(s):", head]
    for mode in summary["modes"]:
        lines.append(_row(mode, median[mode], with_avail, signed=False))
    if diff:
        lines.append("difference against no recording, same round (median over rounds):")
        lines += [_row(mode, d, with_avail, signed=True) for mode, d in diff.items()]
    return lines


def run_line(mode: str, figures: Run, extra: str = "") -> str:
    """One run as measured, one line."""
    lat = "/".join(_fmt(figures.get(f)) for f in LATENCY_FIELDS)
    text = f"  {mode:<5} capture->cmd {lat} ms"
    if any(figures.get(f) is not None for f in AVAILABLE_FIELDS):
        text += " available->cmd " + "/".join(_fmt(figures.get(f)) for f in AVAILABLE_FIELDS)
    text += (
        f", skipped {_fmt(figures.get('skipped'), 0)}, dropped {_fmt(figures.get('dropped'), 0)}"
        f", {_fmt(figures.get('commands'), 0)} commands"
    )
    if figures.get("mb_per_min") is not None:
        text += f", {_fmt(figures.get('mb_per_min'))} MB/min"
    text += (
        f", cpu recorder {_fmt(figures.get('recorder_cpu_pct'))} %"
        f" router {_fmt(figures.get('router_cpu_pct'))} %"
    )
    return text + (f"; {extra}" if extra else "")


def _row(mode: str, values: Mapping[str, float | None], with_avail: bool, *, signed: bool) -> str:
    def group(fields: Sequence[str], width: int) -> str:
        return f" {'/'.join(_fmt(values.get(f), signed=signed) for f in fields):<{width}}"

    row = f"{mode:<6}" + group(LATENCY_FIELDS, 28)
    if with_avail:
        row += group(AVAILABLE_FIELDS, 30)
    for field, width, nd in (
        ("skipped", 8, 0),
        ("dropped", 8, 0),
        ("mb_per_min", 8, 1),
        ("recorder_cpu_pct", 9, 1),
        ("router_cpu_pct", 8, 1),
    ):
        row += f" {_fmt(values.get(field), nd, signed=signed):>{width}}"
    return row


def _fmt(value: float | None, ndigits: int = 1, *, signed: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:+.{ndigits}f}" if signed else f"{value:.{ndigits}f}"


def _median(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None and math.isfinite(v)]
    return float(statistics.median(present)) if present else None


def _minus(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _number(value: Any) -> float | None:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    return float(value) if ok and math.isfinite(value) else None


def _mapping(value: Any) -> Mapping[str, Any]:
    return value if isinstance(value, Mapping) else {}


# -- one run ------------------------------------------------------------------------------


def mb_per_minute(path: Path) -> float | None:
    """The file's size over the span of its messages' log times, MB a minute (None: no
    messages, or not a finished file)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (OSError, ValueError) as exc:
        raise RuntimeError(f"recording {path}: not readable: {exc}") from exc
    stats = None if summary is None else summary.statistics
    if stats is None or stats.message_end_time <= stats.message_start_time:
        return None
    span_min = (stats.message_end_time - stats.message_start_time) / 60e9
    return path.stat().st_size / 1e6 / span_min


def _fly(mode: str, seconds: float, seed: int, tmp: Path) -> tuple[Run, str]:
    """One landing in ``mode``; its figures and a note (load, landed, stop time)."""
    import psutil

    from services.launch import SERVICES, Observer, RunOptions, client_node, one_machine, wait_alive

    record = None if mode == "none" else tmp / "run.mcap"
    opts = RunOptions(
        seed=seed,
        record=None if record is None else str(record),
        record_video="h264" if mode == "h264" else "raw",
        stats_file=str(tmp / "bridge-stats.json"),
        log_level="WARNING",
    )
    names = [*SERVICES, *([] if record is None else ["recorder"])]
    load = os.getloadavg()[0]
    with one_machine(opts, tmp / "logs") as (stack, endpoint):
        with client_node(endpoint, "bench-recording", opts.vehicle) as node:
            observer = Observer(node)
            wait_alive(node, names, stack)
            observer.take_off(stack)
            watched = {p.name: p.popen.pid for p in (*stack.services, *stack.routers)}
            procs = {n: psutil.Process(pid) for n, pid in watched.items()}
            cpu0 = {n: _cpu_s(p) for n, p in procs.items()}
            t0 = time.monotonic()
            landed = observer.until_landed(stack, seconds)
            wall = time.monotonic() - t0
            cpu = {
                n: 100.0 * (used - before) / wall
                for n, p in procs.items()
                if (used := _cpu_s(p)) is not None and (before := cpu0[n]) is not None
            }
            dropped = observer.obs.dropped()
        stop_t0 = time.monotonic()
    stop_s = time.monotonic() - stop_t0  # the recorder writing its backlog, mostly
    try:
        stats = json.loads((tmp / "bridge-stats.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RuntimeError(f"no bridge stats ({exc}): did the bridge exit early?") from None
    size = None if record is None else mb_per_minute(record)
    figures = run_figures(stats, dropped=dropped, mb_per_min=size, cpu_pct=cpu)
    note = (
        f"load {load:.1f}, {'landed' if landed else 'not landed'} after {wall:.1f} s, "
        f"stopped in {stop_s:.1f} s"
    )
    return figures, note


def _cpu_s(proc: Any) -> float | None:
    """User + system CPU seconds of a process so far (None: it has exited)."""
    import psutil

    try:
        return float(sum(proc.cpu_times()[:2]))
    except psutil.Error:
        return None


def run(args: argparse.Namespace) -> int:
    from services.cli.commands.bench import machine_line

    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    bad = [m for m in modes if m not in MODES]
    if bad or not modes or len(set(modes)) != len(modes):
        print(f"helipad bench recording: --modes: a subset of {','.join(MODES)}, got {args.modes}")
        return 2
    if args.repeat < 1 or not args.seconds > 0:
        print("helipad bench recording: --repeat must be >= 1 and --seconds positive")
        return 2
    print(f"machine: {machine_line()}", flush=True)
    rounds: list[dict[str, Run]] = []
    log: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="helipad-bench-recording-") as tmp:
        for i in range(args.repeat):
            print(f"round {i + 1}/{args.repeat}:", flush=True)
            this: dict[str, Run] = {}
            for mode in round_order(i, modes):
                try:
                    figures, note = _fly(mode, args.seconds, args.seed, Path(tmp) / f"{i}-{mode}")
                except RuntimeError as exc:  # one failed run is left out of the medians
                    print(f"  {mode:<5} failed: {exc}", flush=True)
                    log.append({"round": i, "mode": mode, "error": str(exc)})
                    continue
                this[mode] = figures
                log.append({"round": i, "mode": mode, "note": note, **figures})
                print(run_line(mode, figures, note), flush=True)
            rounds.append(this)
    summary = summarise(rounds)
    for line in table_lines(summary):
        print(line)
    if args.json:
        out = {"machine": machine_line(), "seconds": args.seconds, "seed": args.seed}
        print(json.dumps({**out, "runs": log, "summary": summary}))
    return 0
