"""One replay from start to summary: load, plan, (start services), send, compare.

Used by ``helipad replay`` and ``helipad bench replay``. Returns the summary
dict the command prints (``--json``: its last line)::

    {"file", "vehicle", "mode", "speed", "sent": {key: n}, "received": {key: n}, "frames",
     "skipped_live", "search_skipped_live", "moved", "recorded_s", "wall_s",
     "x_realtime", "frames_per_s",
     "timeouts": {"required", "optional"}, "compare": {...} | null}

``compare`` is :meth:`services.replay.compare.Comparison.to_dict`:
identical count, max corner difference (px), max velocity difference, per-key
counts and the first differing messages.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from services.common.procs import client_args
from services.common.zenoh_config import build_config
from services.replay import compare as cmp
from services.replay import engine, plan, stack
from services.replay.recording import (
    INPUT_KEYS,
    Recording,
    ReplayError,
    load_recording,
    select_keys,
)

log = logging.getLogger("helipad.replay")


@dataclass(frozen=True)
class ReplayRequest:
    """Everything ``helipad replay`` was asked to do.

    Attributes
    ----------
    path : str
        The run file.
    options : engine.ReplayOptions
        Pacing and flow control.
    keys : str or None
        ``--keys`` pattern restricting the inputs.
    with_services : bool
        Start a router and the services (else connect with ``zenoh_config``).
    compare : bool
        Compare the fresh outputs with the recorded ones.
    vehicle : str or None
        Vehicle to replay when the file holds several.
    pad : str
        Pad profile the started services use.
    zenoh_config : zenoh.Config or None
        Session config when the services run elsewhere.
    log_dir : str or None
        Keep the started services' logs here (default: a temporary directory).
    """

    path: str
    options: engine.ReplayOptions = field(default_factory=engine.ReplayOptions)
    keys: str | None = None
    with_services: bool = False
    compare: bool = False
    vehicle: str | None = None
    pad: str = "paper"
    zenoh_config: zenoh.Config | None = None
    log_dir: str | None = None


def prepare(request: ReplayRequest) -> tuple[Recording, plan.Plan]:
    """Load and plan (raises ``ReplayError`` / ``ValueError`` with the reason)."""
    recording = load_recording(request.path, request.vehicle)
    names = select_keys(recording.names(), request.keys)
    if not names:
        raise ReplayError(f"{request.path}: none of the input keys {list(INPUT_KEYS)}"
                          f"{' matching ' + repr(request.keys) if request.keys else ''} "
                          "was recorded: nothing to replay")  # fmt: skip
    return recording, plan.build_plan(recording, names, compare=request.compare)


def replay(request: ReplayRequest, should_stop: Callable[[], bool] = lambda: False
           ) -> dict[str, Any]:  # fmt: skip
    """Run one replay; the summary dict (see the module docstring).

    Raises
    ------
    ReplayError, ValueError
        The file cannot be replayed (nothing was sent).
    RuntimeError
        The services did not start, or the Zenoh session could not be opened.
    """
    recording, the_plan = prepare(request)
    vehicle = recording.vehicle
    lane_vehicle = plan.detector_vehicle(vehicle) if request.compare else vehicle
    options = request.options
    if request.with_services and not request.compare and options.fast:
        options = engine.ReplayOptions(**{**vars(options), "wait_detections": True})
    collect = [vehicle, lane_vehicle]
    if request.with_services:
        opts = stack.StackOptions(vehicle, lane_vehicle, request.pad)
        with tempfile.TemporaryDirectory(prefix="helipad-replay-") as tmp:
            log_dir = Path(request.log_dir) if request.log_dir else Path(tmp)
            with stack.started(opts, log_dir) as (procs, endpoint):
                config = build_config(mode="client", connect=[endpoint],
                                      multicast_scouting=False, env={})  # fmt: skip
                with _Session(config) as session:
                    stack.wait_alive(session, stack.alive_keys(opts), procs)
                    log.info("services up on %s (%s)", endpoint, " ".join(client_args(endpoint)))
                    result = engine.run_replay(session, the_plan, options,
                                               collect_vehicles=collect, should_stop=should_stop)
    else:
        config = request.zenoh_config if request.zenoh_config is not None else zenoh.Config()
        with _Session(config) as session:
            result = engine.run_replay(session, the_plan, options, collect_vehicles=collect,
                                       should_stop=should_stop)  # fmt: skip
    return summarize(request, recording, the_plan, result, lane_vehicle)


class _Session:
    """``zenoh.open`` as a context manager that always closes (a RuntimeError on failure)."""

    def __init__(self, config: zenoh.Config) -> None:
        self._config = config
        self._session: zenoh.Session | None = None

    def __enter__(self) -> zenoh.Session:
        try:
            self._session = zenoh.open(self._config)
        except zenoh.ZError as exc:
            raise RuntimeError(f"cannot open the Zenoh session: {exc}") from None
        return self._session

    def __exit__(self, *exc: object) -> None:
        if self._session is not None:
            self._session.close()


def summarize(request: ReplayRequest, recording: Recording, the_plan: plan.Plan,
              result: engine.ReplayResult, lane_vehicle: str) -> dict[str, Any]:  # fmt: skip
    """The summary dict of one replay."""
    wall = max(result.wall_s, 1e-9)
    summary: dict[str, Any] = {
        "file": request.path,
        "vehicle": recording.vehicle,
        "mode": "fast" if request.options.fast else "paced",
        "speed": None if request.options.fast else request.options.speed,
        "sent": dict(sorted(result.sent.items())),
        "received": _received(result, recording.vehicle, lane_vehicle),
        "frames": result.frames,
        "skipped_live": the_plan.skipped_live,
        "search_skipped_live": the_plan.search_skipped_live,
        "moved": dict(the_plan.moved),
        "recorded_s": round(result.recorded_s, 3),
        "wall_s": round(result.wall_s, 3),
        "x_realtime": round(result.recorded_s / wall, 3),
        "frames_per_s": round(result.frames / wall, 2),
        "timeouts": {"required": result.timeouts_required, "optional": result.timeouts_optional},
        "no_subscriber": result.unmatched,
        "compare": None,
    }
    if request.compare:
        summary["compare"] = compare_result(recording, result, lane_vehicle).to_dict()
    return summary


def _received(result: engine.ReplayResult, vehicle: str, lane_vehicle: str) -> dict[str, int]:
    out = {name: len(p) for name, p in result.fresh_of(vehicle).items()}
    if lane_vehicle != vehicle:
        out.update({f"{name} (detector lane)": len(p)
                    for name, p in result.fresh_of(lane_vehicle).items()})  # fmt: skip
    return dict(sorted(out.items()))


def compare_result(recording: Recording, result: engine.ReplayResult,
                   lane_vehicle: str) -> cmp.Comparison:  # fmt: skip
    """Recorded outputs against the collected ones (detections from the detector lane)."""
    recorded = {name: [m.payload for m in recording.by_name(name)] for name in plan.OUTPUT_KEYS}
    fresh_main = result.fresh_of(recording.vehicle)
    fresh_lane = result.fresh_of(lane_vehicle)
    fresh = {name: fresh_main.get(name, []) for name in plan.OUTPUT_KEYS if name != "detection"}
    fresh["detection"] = fresh_lane.get("detection", [])
    return cmp.compare_outputs(recorded, fresh)
