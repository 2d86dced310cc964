"""One replay from start to summary: load, (plan, start services, send), compare.

Used by ``helipad replay`` and ``helipad bench replay``. Three modes:

* ``in-process`` (default): each service's class fed its recorded inputs, lock-step,
  no bus (:mod:`services.replay.inprocess`).
* ``processes``: a router and the services started as processes, the recording
  published to them over Zenoh (:mod:`services.replay.plan`, ``engine``, ``stack``).
* ``bus``: published over Zenoh to whatever listens (the Zenoh flags say where).

Returns the summary dict the command prints (``--json``: its last line)::

    {"file", "vehicle", "mode", "speed", "sent": {key: n}, "received": {key: n}, "frames",
     "skipped_live", "search_skipped_live", "recorded_s", "wall_s", "x_realtime",
     "frames_per_s", "timeouts": {"required", "optional"}, "no_subscriber",
     "library_errors", "video": {...} | null, "compare": {...} | null}

``video`` (files that keep the camera as H.264): what decoding it gave, and ``exact``
(the frames are the live ones: the bridge's own units, none lost or unreadable).

``compare`` is :meth:`services.replay.compare.Comparison.to_dict`: identical count,
max corner difference (px), max velocity difference, per-key counts and the first
differing messages.
"""

from __future__ import annotations

import logging
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import schemas
from helipad.pad import DEFAULT_PAD
from schemas.io import service_io
from services.replay import compare as cmp
from services.replay.recording import (
    INPUT_KEYS,
    OUTPUT_KEYS,
    REPLAYED,
    PayloadReader,
    Recording,
    ReplayError,
    load_recording,
)

log = logging.getLogger("helipad.replay")

#: How a replay runs (see the module docstring).
MODES = ("in-process", "processes", "bus")


@dataclass(frozen=True)
class ReplayRequest:
    """Everything ``helipad replay`` was asked to do.

    Attributes
    ----------
    path : str
        The run file.
    options : engine.ReplayOptions or None
        Pacing and flow control over a bus (None: the defaults).
    keys : str or None
        ``--keys`` pattern restricting the inputs published over a bus.
    mode : str
        One of :data:`MODES`.
    compare : bool
        Compare the fresh outputs with the recorded ones.
    vehicle : str or None
        Vehicle to replay when the file holds several.
    pad : str
        Pad profile of the services.
    zenoh_config : zenoh.Config or None
        Session config of ``bus`` mode.
    log_dir : str or None
        Keep the started services' logs here (default: a temporary directory).
    env : mapping or None
        Environment the in-process services' settings read (default ``os.environ``,
        which the started processes inherit).
    """

    path: str
    options: Any = None
    keys: str | None = None
    mode: str = "in-process"
    compare: bool = False
    vehicle: str | None = None
    pad: str = DEFAULT_PAD
    zenoh_config: Any = None
    log_dir: str | None = None
    env: Mapping[str, str] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES}, got {self.mode!r}")
        if self.mode == "in-process" and self.keys is not None:
            raise ValueError(
                "keys: selects what is published over a bus (--processes or "
                "--bus), not what in-process replay feeds"
            )


def replay(
    request: ReplayRequest, should_stop: Callable[[], bool] = lambda: False
) -> dict[str, Any]:
    """Run one replay; the summary dict (see the module docstring).

    Raises
    ------
    ReplayError, ValueError
        The file cannot be replayed (nothing was sent), or bad settings.
    RuntimeError
        The services did not start, or the Zenoh session could not be opened.
    """
    if request.mode == "in-process":
        return replay_in_process(request)
    from services.replay import bus

    return bus.replay_over_bus(request, should_stop)


def replay_in_process(request: ReplayRequest) -> dict[str, Any]:
    """Feed each service's class its recorded inputs (``services.replay.inprocess``)."""
    from services.replay import inprocess

    recording = load_recording(request.path, request.vehicle)
    if request.compare and not recording.names() & set(OUTPUT_KEYS):
        raise ReplayError(
            f"{request.path}: no recorded outputs ({', '.join(OUTPUT_KEYS)}) to compare with"
        )
    env = os.environ if request.env is None else request.env
    start = time.perf_counter()
    runs = inprocess.replay_in_process(
        recording, env=env, flags={"pad": request.pad}, condensed=True
    )
    wall = time.perf_counter() - start
    if not runs:
        raise ReplayError(
            f"{request.path}: none of the services' inputs "
            f"{list(INPUT_KEYS)} was recorded: nothing to replay"
        )
    fresh: dict[str, list[bytes | cmp.Condensed]] = {}
    sent: Counter[str] = Counter()
    not_consumed: Counter[str] = Counter()
    for run in runs:
        for key, payloads in run.outputs.items():
            fresh.setdefault(key, []).extend(payloads)
        sent.update({f"{run.name} {key}": n for key, n in run.fed.items()})
        not_consumed.update({f"{run.name} {key}": n for key, n in run.not_consumed.items()})
    frames = max((r.fed["camera/image"] for r in runs), default=0)
    summary = base_summary(request, recording, sent, fresh, frames, wall)
    summary["skipped_live"] = not_consumed["tracker camera/image"]
    summary["search_skipped_live"] = not_consumed["detector camera/search"]
    summary["library_errors"] = sum(r.library_errors for r in runs)
    summary["services"] = {r.name: round(r.wall_s, 4) for r in runs}
    if request.compare:
        summary["compare"] = compare_with_recording(recording, fresh).to_dict()
    return summary


def recorded_span_s(recording: Recording) -> float:
    """Log time from the first to the last recorded input (s)."""
    times = [m.log_time_ns for m in recording.messages if m.name in INPUT_KEYS]
    return (max(times) - min(times)) / 1e9 if times else 0.0


def base_summary(
    request: ReplayRequest,
    recording: Recording,
    sent: Mapping[str, int],
    fresh: Mapping[str, Sequence[bytes | cmp.Condensed]],
    frames: int,
    wall_s: float,
) -> dict[str, Any]:
    """The summary fields every mode has (the bus modes fill in their timeouts)."""
    recorded_s = recorded_span_s(recording)
    wall = max(wall_s, 1e-9)
    options = request.options
    fast = options is not None and options.fast
    return {
        "file": request.path,
        "vehicle": recording.vehicle,
        "mode": request.mode
        if request.mode == "in-process"
        else f"{request.mode}, {'fast' if fast else 'paced'}",
        "speed": None if fast or options is None else options.speed,
        "sent": dict(sorted(sent.items())),
        "received": dict(sorted((k, len(v)) for k, v in fresh.items())),
        "frames": frames,
        "skipped_live": 0,
        "search_skipped_live": 0,
        "recorded_s": round(recorded_s, 3),
        "wall_s": round(wall_s, 4),
        "x_realtime": round(recorded_s / wall, 3),
        "frames_per_s": round(frames / wall, 2),
        "timeouts": {"required": 0, "optional": 0},
        "no_subscriber": False,
        "library_errors": 0,
        "video": None if recording.video is None else recording.video.to_dict(),
        "compare": None,
    }


def compare_with_recording(
    recording: Recording, fresh: Mapping[str, Sequence[bytes | cmp.Condensed]]
) -> cmp.Comparison:
    """The recorded outputs of the replayed services against the fresh ones (the large
    ones condensed as they are read)."""
    with PayloadReader() as reader:
        recorded = {
            name: [cmp.condense(name, reader.payload(m)) for m in recording.by_name(name)]
            for name in OUTPUT_KEYS
        }
        last = _last_step_seqs(recording, reader)
    fresh_lists = {name: list(fresh.get(name, [])) for name in OUTPUT_KEYS}
    return cmp.compare_outputs(recorded, fresh_lists, last)


def _last_step_seqs(recording: Recording, reader: PayloadReader) -> dict[str, int]:
    """Per output key, the newest seq any output of its service was recorded with: its
    last step live, whose other outputs the recording may have lost when the run
    stopped (a service stopped between two puts, a last batch never flushed)."""
    out: dict[str, int] = {}
    for service in REPLAYED:
        io = service_io(service)
        seqs = [
            seq
            for name in io.outputs
            for m in recording.by_name(name)[-1:]
            if (seq := _seq_of(reader.payload(m))) is not None
        ]
        for name in io.outputs if seqs else ():
            out[name] = max(seqs)
    return out


def _seq_of(payload: bytes) -> int | None:
    try:
        seq = getattr(schemas.decode_any(payload), "seq", None)
    except schemas.DecodeError:
        return None
    return seq if isinstance(seq, int) else None
