"""``helipad report``: PNG plots and an index.html from one run file.

Plots: the IBVS error norm against time (the paper's figures 4-6), the
velocity commands, the altitude, the landing phase and the track status over
time, the latency from frame receive to command receive, and for simulated
runs (``sim/truth`` present) the top-down trajectory over the pad with the
touchdown error. A plot whose data is absent is listed as missing in the
page; an unfinished file is reported as such and plotted as far as it reads.

Time axes are seconds of message stamp (``stamp_ns``, the capture time of the
source frame, docs/architecture.md §4.1) from the first stamp of the run, so a replay
plots exactly like the run it replays. Latency uses the recorder's receive
times (one clock): command receive minus receive of the frame it names.
"""

from __future__ import annotations

import html
import math
import os
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Message

import schemas
from schemas import DecodeError
from schemas import keys as schema_keys
from schemas.messages import IBVS_PHASES, TRACK_STATUSES
from services.mcaptools.recover import ScanState, scan
from services.mcaptools.viewshot import view_shot

#: Keys the report reads (schemas.keys names).
REPORT_KEYS = (
    "camera/image",
    "ibvs/status",
    "cmd/velocity",
    "altitude",
    "track",
    "detection",
    "sim/truth",
    "state",
    "cmd/land",
)

#: The camera view with its overlays, drawn from the viewing channels.
CAMERA_VIEW_PNG = "camera_view.png"

#: Drone height under which it counts as touched down (sim truth), metres.
TOUCHDOWN_Z_M = 0.05

PHASES = IBVS_PHASES
#: Track statuses bottom to top: worst to best.
TRACK_STATES = tuple(sorted(TRACK_STATUSES, key=("searching", "lost", "tracking").index))


@dataclass
class RunData:
    """Decoded messages of one vehicle: key name -> list of (log_time_ns, message)."""

    vehicle: str
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=lambda: defaultdict(list))
    decode_errors: int = 0
    state: ScanState | None = None

    def stamps_s(self, name: str, t0_ns: int) -> np.ndarray:
        return np.array([(m.stamp_ns - t0_ns) / 1e9 for _, m in self.messages.get(name, [])])

    def values(self, name: str, attr: str) -> np.ndarray:
        return np.array([getattr(m, attr) for _, m in self.messages.get(name, [])], dtype=float)


def load_run(path: str | os.PathLike[str], vehicle: str | None = None) -> RunData:
    """Decode the report's keys of one vehicle (the busiest one when not given)."""
    state = ScanState(os.fspath(path))
    wanted: dict[int, tuple[str, str, type]] = {}
    per_vehicle: dict[str, dict[str, list[tuple[int, Any]]]] = defaultdict(
        lambda: defaultdict(list)
    )
    errors: dict[str, int] = defaultdict(int)
    for record in scan(path, state):
        if isinstance(record, Channel):
            try:
                veh, spec = schema_keys.spec_for_key_expr(record.topic)
            except ValueError:
                continue
            if spec.name in REPORT_KEYS:
                wanted[record.id] = (veh, spec.name, spec.msg_type)
        elif isinstance(record, Message) and record.channel_id in wanted:
            veh, name, msg_type = wanted[record.channel_id]
            msg: Any
            try:
                msg = schemas.decode(record.data, msg_type)
            except DecodeError:
                errors[veh] += 1
                continue
            if name == "camera/image":
                msg = _FrameStamp(msg.stamp_ns, msg.seq)  # pixels are not needed here
            per_vehicle[veh][name].append((record.log_time, msg))
    if vehicle is None:
        vehicle = max(
            per_vehicle,
            key=lambda v: sum(map(len, per_vehicle[v].values())),
            default=schema_keys.DEFAULT_VEHICLE,
        )
    data = RunData(vehicle, per_vehicle.get(vehicle, defaultdict(list)), errors[vehicle], state)
    for items in data.messages.values():
        items.sort(key=lambda item: (item[1].stamp_ns, item[0]))
    return data


@dataclass(frozen=True)
class _FrameStamp:
    stamp_ns: int
    seq: int


@dataclass
class Report:
    """What ``make_report`` wrote. ``missing`` lists plots not drawn and why."""

    index_html: str
    figures: list[str]
    missing: list[str]
    summary: dict[str, Any]


def make_report(
    path: str | os.PathLike[str], out_dir: str | os.PathLike[str], *, vehicle: str | None = None
) -> Report:
    """Write the PNGs and ``index.html`` of ``path`` into ``out_dir`` (created).

    Raises ``recover.NotMcapError`` when the input is not an MCAP file.
    """
    import matplotlib

    matplotlib.use("Agg")
    data = load_run(path, vehicle)
    os.makedirs(out_dir, exist_ok=True)
    t0 = _t0_ns(data)
    figures: list[tuple[str, str]] = []
    missing: list[str] = []
    summary: dict[str, Any] = {
        "file": os.fspath(path),
        "vehicle": data.vehicle,
        "complete": bool(data.state and data.state.complete),
        "problem": data.state.problem if data.state else None,
        "decode_errors": data.decode_errors,
        "counts": {k: len(v) for k, v in sorted(data.messages.items())},
    }
    plots = (
        ("error_norm.png", "IBVS error norm against time (paper figures 4-6)", _plot_error),
        ("velocity.png", "Velocity commands (body FLU)", _plot_velocity),
        ("altitude.png", "Altitude", _plot_altitude),
        ("states.png", "Landing phase and track status", _plot_states),
        ("latency.png", "Latency: frame receive to velocity command receive", _plot_latency),
        ("trajectory.png", "Top-down trajectory over the pad (simulation truth)", _plot_trajectory),
    )
    for filename, title, plot in plots:
        why_not = plot(data, t0, os.path.join(out_dir, filename), summary)
        if why_not is None:
            figures.append((filename, title))
        else:
            missing.append(f"{title}: {why_not}")
    title = "Camera view with the detection and track overlays (the viewing channels)"
    why_not = _camera_view(path, data, os.path.join(out_dir, CAMERA_VIEW_PNG), summary)
    if why_not is None:
        figures.append((CAMERA_VIEW_PNG, title))
    else:
        missing.append(f"{title}: {why_not}")
    index = os.path.join(out_dir, "index.html")
    with open(index, "w", encoding="utf-8") as f:
        f.write(_html(summary, figures, missing))
    return Report(index, [os.path.join(out_dir, f) for f, _ in figures], missing, summary)


def _camera_view(
    path: str | os.PathLike[str], data: RunData, out: str, summary: dict
) -> str | None:
    """The last tracked frame as the viewing channels show it (any of their formats)."""
    tracked = [m.stamp_ns for _, m in data.messages.get("track", []) if m.status == "tracking"]
    frames = [m.stamp_ns for _, m in data.messages.get("camera/image", [])]
    if not tracked and not frames:
        return "no track or camera/image messages to pick a frame by"
    shot = view_shot(path, data.vehicle, tracked[-1] if tracked else frames[-1])
    summary["view_formats"] = dict(shot.formats) or None
    if shot.image is None:
        return shot.why_not
    cv2.imwrite(out, shot.image)
    summary["camera_view_overlays"] = ", ".join(shot.overlays) or "none"
    return None


def _t0_ns(data: RunData) -> int:
    firsts = [items[0][1].stamp_ns for items in data.messages.values() if items]
    return min(firsts) if firsts else 0


def _figure(height_in: float = 3.6) -> tuple[Any, Any]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, height_in), dpi=110)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _save(fig: Any, out: str) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def _shade_phases(ax: Any, data: RunData, t0: int) -> None:
    """Background bands per landing phase, so every time plot reads against it.

    The last phase lasts until the last message of the run (a "landed" status
    is published once, but the drone stays landed).
    """
    items = data.messages.get("ibvs/status", [])
    if not items:
        return
    colors = {
        "servoing": "#dbe9f6",
        "landing": "#fde2c8",
        "landed": "#d5efd5",
        "aborted": "#f6d5d5",
    }
    t = [(m.stamp_ns - t0) / 1e9 for _, m in items]
    t_end = max((v[-1][1].stamp_ns - t0) / 1e9 for v in data.messages.values() if v)
    phases = [m.phase for _, m in items]
    start = 0
    for i in range(1, len(items) + 1):
        if i == len(items) or phases[i] != phases[start]:
            end_t = t[i] if i < len(items) else t_end
            if phases[start] in colors:
                ax.axvspan(t[start], end_t, color=colors[phases[start]], lw=0, zorder=0)
            start = i


def _plot_error(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    items = data.messages.get("ibvs/status", [])
    if not items:
        return "no ibvs/status messages in the file"
    t = data.stamps_s("ibvs/status", t0)
    e = data.values("ibvs/status", "error_norm")
    fig, ax = _figure()
    _shade_phases(ax, data, t0)
    ax.plot(t, e, color="C0", lw=1.6, label="error norm")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"||e||  ({items[0][1].error_metric})")
    ax.set_title("IBVS error norm (shaded: servoing / landing / landed)")
    ax.set_ylim(bottom=0)
    _save(fig, out)
    servo = [m.error_norm for _, m in items if m.phase in ("servoing", "landing")]
    summary["error_norm_final"] = float(servo[-1]) if servo else None
    summary["error_norm_max"] = float(max(servo)) if servo else None
    return None


def _plot_velocity(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    if not data.messages.get("cmd/velocity"):
        return "no cmd/velocity messages in the file"
    t = data.stamps_s("cmd/velocity", t0)
    fig, ax = _figure()
    _shade_phases(ax, data, t0)
    for attr, label in (("vx_mps", "vx (forward)"), ("vy_mps", "vy (left)"), ("vz_mps", "vz (up)")):
        ax.plot(t, data.values("cmd/velocity", attr), lw=1.4, label=f"{label} [m/s]")
    ax.set_ylabel("velocity [m/s]")
    ax.set_xlabel("time [s]")
    ax2 = ax.twinx()
    ax2.plot(
        t,
        data.values("cmd/velocity", "yaw_rate_radps"),
        color="C3",
        lw=1.2,
        ls="--",
        label="yaw rate [rad/s]",
    )
    ax2.set_ylabel("yaw rate [rad/s]", color="C3")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize=8)
    ax.set_title("Velocity commands (body FLU)")
    _save(fig, out)
    return None


def _plot_altitude(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    alt = data.messages.get("altitude", [])
    truth = data.messages.get("sim/truth", [])
    if not alt and not truth:
        return "no altitude or sim/truth messages in the file"
    fig, ax = _figure()
    _shade_phases(ax, data, t0)
    if alt:
        ax.plot(
            data.stamps_s("altitude", t0),
            data.values("altitude", "z_m"),
            "o-",
            ms=3,
            lw=1.2,
            label=f"altitude ({alt[0][1].source})",
        )
    if truth:
        ax.plot(
            data.stamps_s("sim/truth", t0),
            data.values("sim/truth", "drone_z_m"),
            color="k",
            lw=0.8,
            alpha=0.6,
            label="sim truth z",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("height [m]")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Altitude (the IBVS depth Z)")
    _save(fig, out)
    return None


def _plot_states(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    status = data.messages.get("ibvs/status", [])
    track = data.messages.get("track", [])
    if not status and not track:
        return "no ibvs/status or track messages in the file"
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9.0, 3.6), dpi=110, sharex=True)
    rows = (
        (axes[0], "ibvs/status", "phase", PHASES, "landing phase"),
        (axes[1], "track", "status", TRACK_STATES, "track status"),
    )
    for ax, name, attr, levels, label in rows:
        items = data.messages.get(name, [])
        ax.grid(True, alpha=0.3)
        ax.set_yticks(range(len(levels)), levels, fontsize=8)
        ax.set_ylim(-0.5, len(levels) - 0.5)
        ax.set_ylabel(label, fontsize=9)
        if not items:
            ax.text(0.5, 0.5, f"no {name} messages", transform=ax.transAxes, ha="center")
            continue
        values = [getattr(m, attr) for _, m in items]
        y = [levels.index(v) if v in levels else -1 for v in values]
        ax.step(data.stamps_s(name, t0), y, where="post", lw=1.6)
    axes[1].set_xlabel("time [s]")
    axes[0].set_title("Landing phase and track status over time")
    _save(fig, out)
    if track:
        states = [m.status for _, m in track]
        summary["track_fraction_tracking"] = states.count("tracking") / len(states)
    return None


def _plot_latency(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    cmds = data.messages.get("cmd/velocity", [])
    frames = {m.stamp_ns: log for log, m in data.messages.get("camera/image", [])}
    if not cmds:
        return "no cmd/velocity messages in the file"
    if not frames:
        return "no camera/image messages to match the commands' frame stamps against"
    lat_ms = np.array([(log - frames[m.stamp_ns]) / 1e6 for log, m in cmds if m.stamp_ns in frames])
    if not len(lat_ms):
        return "no velocity command names a recorded frame (stamps do not match)"
    fig, ax = _figure(3.2)
    ax.hist(lat_ms, bins=min(40, max(5, len(lat_ms) // 5)), color="C2", alpha=0.85)
    med, p95 = float(np.median(lat_ms)), float(np.percentile(lat_ms, 95))
    ax.axvline(med, color="k", lw=1, label=f"median {med:.1f} ms")
    ax.axvline(p95, color="k", lw=1, ls="--", label=f"p95 {p95:.1f} ms")
    ax.set_xlabel("frame receive -> command receive [ms]")
    ax.set_ylabel("commands")
    ax.legend(fontsize=8)
    ax.set_title(f"Latency over {len(lat_ms)} commands ({len(cmds) - len(lat_ms)} unmatched)")
    _save(fig, out)
    summary["latency_ms_median"] = med
    summary["latency_ms_p95"] = p95
    return None


def _plot_trajectory(data: RunData, t0: int, out: str, summary: dict) -> str | None:
    truth = data.messages.get("sim/truth", [])
    if not truth:
        return "no sim/truth messages (not a simulated run)"
    x = data.values("sim/truth", "drone_x_m")
    y = data.values("sim/truth", "drone_y_m")
    z = data.values("sim/truth", "drone_z_m")
    last = truth[-1][1]
    touch = _touchdown_index(z)
    fig, ax = _figure(6.0)
    # Top-down, north (world x) up and east (-y, since y is left) to the right.
    points = ax.scatter(-y, x, c=z, s=6, cmap="viridis", zorder=3)
    fig.colorbar(points, ax=ax, label="height [m]")
    ax.plot(-y, x, color="0.5", lw=0.6, zorder=2)
    px, py = last.pad_x_m, last.pad_y_m
    ax.plot(-py, px, "r+", ms=16, mew=2, zorder=4, label="pad centre")
    # The pad's heading (its x-forward axis) as an arrow, in the same east/north axes.
    tip = (-py - 0.3 * math.sin(last.pad_yaw_rad), px + 0.3 * math.cos(last.pad_yaw_rad))
    ax.annotate("", xy=tip, xytext=(-py, px), arrowprops={"arrowstyle": "->", "color": "r"})
    ax.plot(-y[0], x[0], "ks", ms=6, label="start")
    if touch is not None:
        err_m = float(math.hypot(x[touch] - px, y[touch] - py))
        yaw_err = _wrap(truth[touch][1].drone_yaw_rad - last.pad_yaw_rad)
        ax.plot(
            -y[touch],
            x[touch],
            "rx",
            ms=10,
            mew=2,
            zorder=5,
            label=f"touchdown: {100 * err_m:.1f} cm, yaw {math.degrees(yaw_err):.1f} deg",
        )
        summary["touchdown_error_m"] = err_m
        summary["touchdown_yaw_error_deg"] = math.degrees(yaw_err)
        summary["touchdown_time_s"] = (truth[touch][1].stamp_ns - t0) / 1e9
    else:
        summary["touchdown_error_m"] = None
        ax.set_title("no touchdown in this run")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]  (world -y)")
    ax.set_ylabel("north [m]  (world x)")
    ax.legend(loc="best", fontsize=8)
    if touch is not None:
        ax.set_title("Top-down trajectory (colour: height)")
    _save(fig, out)
    return None


def _touchdown_index(z_m: np.ndarray) -> int | None:
    """First sample at or under TOUCHDOWN_Z_M after the highest point."""
    if not len(z_m):
        return None
    top = int(np.argmax(z_m))
    below = np.nonzero(z_m[top:] <= TOUCHDOWN_Z_M)[0]
    return top + int(below[0]) if len(below) else None


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _html(summary: dict, figures: list[tuple[str, str]], missing: list[str]) -> str:
    esc = html.escape
    rows = "".join(
        f"<tr><th>{esc(str(k))}</th><td>{esc(_fmt(v))}</td></tr>" for k, v in summary.items()
    )
    status = (
        ""
        if summary.get("complete")
        else (
            f"<p class=warn>This file is not complete: {esc(str(summary.get('problem')))}. "
            "Plots show what could be read; <code>helipad mcap recover</code> rewrites it.</p>"
        )
    )
    missing_html = "".join(f"<li>{esc(m)}</li>" for m in missing)
    figs = "".join(
        f"<figure><img src='{esc(f)}' alt='{esc(t)}'><figcaption>{esc(t)}</figcaption></figure>"
        for f, t in figures
    )
    return (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>helipad run report: {esc(os.path.basename(str(summary['file'])))}</title>"
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}"
        "img{max-width:100%}th{text-align:left;padding-right:1em}.warn{color:#a00}"
        "figure{margin:1.5em 0}</style></head><body>"
        f"<h1>Run report: {esc(str(summary['file']))}</h1>{status}"
        f"<table>{rows}</table>"
        + (f"<h2>Missing</h2><ul>{missing_html}</ul>" if missing else "")
        + f"{figs}</body></html>"
    )


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {v}" for k, v in value.items())
    return str(value)
