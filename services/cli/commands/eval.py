"""``helipad eval``: closed-loop landings in process (no Zenoh), with statistics.

The default perception is the real vision chain (renderer -> detector ->
tracker); ``--oracle`` swaps in projected true corners for a fast check of
the control law, and says so in the output.

The servo and landing settings are the live ``ibvs`` service's
(``helipad.servo_settings.ServoSettings``), resolved the same way: defaults, the
settings file (``--settings`` or ``$HELIPAD_SETTINGS``, its ``ibvs:`` section),
``HELIPAD_*`` environment, then flags (``--law``, ``--max-speed-xy-mps``, ...).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.evaluate import LAWS
    from helipad.pad import DEFAULT_PAD
    from helipad.servo_settings import ServoSettings
    from helipad.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS
    from services.common.settings import add_settings_args

    p = sub.add_parser(
        "eval",
        help="fly simulated closed-loop landings and print statistics",
        description="Fly simulated closed-loop landings and print statistics. "
        f"Servo laws (--law): {', '.join(LAWS)}.",
    )
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        choices=sorted(SCENARIOS),
        help=f"scenario (default {DEFAULT_SCENARIO})",
    )
    p.add_argument("--trials", type=int, default=20, help="number of trials (default 20)")
    p.add_argument("--seed", type=int, default=0, help="trial i uses seed SEED + i (default 0)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--pad", default=DEFAULT_PAD, help=f"pad profile (default {DEFAULT_PAD})")
    p.add_argument(
        "--pad-speed",
        type=float,
        default=None,
        help="fix the pad speed in m/s, 0-0.5 (default: the scenario's)",
    )
    p.add_argument(
        "--video-latency-ms",
        type=float,
        default=None,
        metavar="N",
        help="delay every frame N ms from capture to the servo, 0-2000 "
        "(default: the scenario's; none but for bebop, 120-250 ms a flight)",
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="ORACLE features (projected true corners) instead of the vision chain",
    )
    p.add_argument(
        "--plot",
        metavar="DIR",
        type=Path,
        default=None,
        help="write a PNG of error norm against time for the first trial",
    )
    p.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    add_settings_args(p, ServoSettings)  # the ibvs service's servo and landing settings
    p.set_defaults(func=run)


def _progress(done: int, total: int, ok: int) -> None:
    width = 30
    filled = int(width * done / total)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} ok {ok}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _one(job: tuple[str, int, Any, str, str, float | None, float | None]) -> Any:
    from helipad.evaluate import run_one

    scenario, seed, servo, perception, pad, speed, video_latency_ms = job
    return run_one(
        scenario,
        seed,
        servo=servo,
        perception=perception,
        pad=pad,
        pad_speed_mps=speed,
        video_latency_ms=video_latency_ms,
    )


def servo_settings_from_args(args: argparse.Namespace) -> Any:
    """The ``ServoSettings`` the live ibvs service would fly with these flags and files."""
    from helipad.servo_settings import ServoSettings
    from services.common.settings import settings_from_args
    from services.ibvs.service import SERVICE, IbvsSettings

    # Resolved as the service's whole settings, so its file section and env apply as is.
    flags = argparse.Namespace(
        **{
            k: v
            for k, v in vars(args).items()
            if k == "settings" or k in ServoSettings.__dataclass_fields__
        }
    )
    return settings_from_args(IbvsSettings, flags, service=SERVICE).servo_part()


def run(args: argparse.Namespace) -> int:
    from helipad.evaluate import POS_TOL_M, YAW_TOL_DEG, summarise
    from helipad.pad import get_profile

    if args.trials < 1 or args.jobs < 1:
        print("helipad eval: --trials and --jobs must be >= 1", file=sys.stderr)
        return 2
    try:
        get_profile(args.pad)
        if args.pad_speed is not None and not 0 <= args.pad_speed <= 0.5:
            raise ValueError("--pad-speed must be in [0, 0.5] m/s")
        if args.video_latency_ms is not None and not 0 <= args.video_latency_ms <= 2000:
            raise ValueError("--video-latency-ms must be in [0, 2000]")
        servo = servo_settings_from_args(args)
    except ValueError as exc:
        print(f"helipad eval: {exc}", file=sys.stderr)
        return 2
    perception = "oracle" if args.oracle else "vision"
    jobs = [
        (
            args.scenario,
            args.seed + i,
            servo,
            perception,
            args.pad,
            args.pad_speed,
            args.video_latency_ms,
        )
        for i in range(args.trials)
    ]
    results: list[Any] = []
    ok = 0
    if args.jobs == 1:
        for job in jobs:
            results.append(_one(job))
            ok += results[-1].success(POS_TOL_M, YAW_TOL_DEG)
            _progress(len(results), len(jobs), ok)
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for r in pool.map(_one, jobs):
                results.append(r)
                ok += r.success(POS_TOL_M, YAW_TOL_DEG)
                _progress(len(results), len(jobs), ok)
    summary = summarise(results, args.scenario)
    summary.update(
        {
            "law": servo.law,
            "perception": perception,
            "seed": args.seed,
            "servo_settings": _changed(servo),
            "video_latency_ms": args.video_latency_ms,
        }
    )  # None: the scenario's
    if args.plot is not None:
        path = write_plot(results[0], args.plot, servo.law)
        summary["plot"] = str(path)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_table(summary)
    return 0


def _changed(servo: Any) -> dict[str, Any]:
    """The servo settings that differ from their defaults (the law aside)."""
    from dataclasses import fields

    return {
        f.name: getattr(servo, f.name)
        for f in fields(servo)
        if f.name != "law" and getattr(servo, f.name) != f.default
    }


def _fmt(value: float | None, scale: float = 1.0, unit: str = "") -> str:
    return "-" if value is None else f"{value * scale:.2f}{unit}"


def _print_table(s: dict[str, Any]) -> None:
    print(
        f"scenario {s['scenario']}  law {s['law']}  perception {s['perception']}  "
        f"trials {s['trials']}  landed {s['landed']}  success {100 * s['success_rate']:.1f} %"
    )
    if s.get("video_latency_ms"):
        print(f"video latency {s['video_latency_ms']:g} ms (capture to servo)")
    if s.get("servo_settings"):
        print("settings " + "  ".join(f"{k} {v}" for k, v in s["servo_settings"].items()))
    pe, ye, tl = s["pos_err_m"], s["yaw_err_deg"], s["time_to_land_s"]
    print(
        f"pos_err  p50 {_fmt(pe['p50'], 100, ' cm')}  p95 {_fmt(pe['p95'], 100, ' cm')}  "
        f"max {_fmt(pe['max'], 100, ' cm')}"
    )
    print(
        f"yaw_err  p50 {_fmt(ye['p50'], 1, '°')}  p95 {_fmt(ye['p95'], 1, '°')}  "
        f"max {_fmt(ye['max'], 1, '°')}"
    )
    print(f"time_to_land  p50 {_fmt(tl['p50'], 1, ' s')}  p95 {_fmt(tl['p95'], 1, ' s')}")
    if "plot" in s:
        print(f"plot {s['plot']}")


def write_plot(result: Any, out_dir: Path, law: str) -> Path:
    """Error norm, altitude and horizontal offset against time for one landing (paper figs 4-6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    s = result.series
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    axes[0].plot(s["t_s"], s["error_norm"], lw=1.2)
    axes[0].set_ylabel("‖s - s*‖")
    axes[0].set_yscale("log")
    axes[0].set_title(
        f"{result.scenario}, law {law}, {result.perception}, seed {result.seed}: "
        f"{'landed' if result.landed else 'not landed'}, "
        f"{100 * result.pos_err_m:.1f} cm, {result.yaw_err_deg:.1f}°"
    )
    axes[1].plot(s["t_s"], s["z_m"], lw=1.2)
    axes[1].set_ylabel("height (m)")
    axes[2].plot(s["t_s"], [100 * v for v in s["pos_err_m"]], lw=1.2)
    axes[2].set_ylabel("offset (cm)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if result.land_issued_s is not None:  # after it: the drone's own land manoeuvre
            ax.axvline(result.land_issued_s, color="0.4", ls="--", lw=0.8)
    if result.land_issued_s is not None:
        axes[1].annotate(
            "land issued",
            (result.land_issued_s, axes[1].get_ylim()[1]),
            textcoords="offset points",
            xytext=(4, -12),
            fontsize=8,
            color="0.3",
        )
    fig.tight_layout()
    path = out_dir / f"eval_{result.scenario}_{law}_{result.perception}_seed{result.seed}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
