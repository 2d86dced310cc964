"""``--processes`` and ``--bus``: a replay published over Zenoh, outputs collected back.

``processes`` starts a router and the services (:mod:`services.replay.stack`) and
replays through them; ``bus`` publishes with the given Zenoh config to whatever
listens. The plan (:mod:`services.replay.plan`) says what is sent and awaited, the
engine (:mod:`services.replay.engine`) sends it.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from services.common.procs import client_args
from services.common.zenoh_config import build_config
from services.replay import engine, plan, stack
from services.replay.recording import (
    INPUT_KEYS,
    OUTPUT_KEYS,
    Recording,
    ReplayError,
    load_recording,
    select_keys,
)
from services.replay.run import ReplayRequest, base_summary, compare_with_recording

log = logging.getLogger("helipad.replay")


def prepare(request: ReplayRequest) -> tuple[Recording, plan.Plan]:
    """Load and plan (raises ``ReplayError`` / ``ValueError`` with the reason)."""
    recording = load_recording(request.path, request.vehicle)
    names = select_keys(recording.names(), request.keys)
    if not names:
        raise ReplayError(
            f"{request.path}: none of the input keys {list(INPUT_KEYS)}"
            f"{' matching ' + repr(request.keys) if request.keys else ''} "
            "was recorded: nothing to replay"
        )
    return recording, plan.build_plan(recording, names, compare=request.compare)


def replay_over_bus(
    request: ReplayRequest, should_stop: Callable[[], bool] = lambda: False
) -> dict[str, Any]:
    """Publish the plan over Zenoh and collect the outputs; the summary dict."""
    recording, the_plan = prepare(request)
    vehicle = recording.vehicle
    lane_vehicle = plan.detector_vehicle(vehicle) if request.compare else vehicle
    options = request.options if request.options is not None else engine.ReplayOptions()
    processes = request.mode == "processes"
    if processes and not request.compare and options.fast:
        options = engine.ReplayOptions(**{**vars(options), "wait_detections": True})
    collect = [vehicle, lane_vehicle]
    if processes:
        opts = stack.StackOptions(vehicle, lane_vehicle, request.pad)
        with tempfile.TemporaryDirectory(prefix="helipad-replay-") as tmp:
            log_dir = Path(request.log_dir) if request.log_dir else Path(tmp)
            with stack.started(opts, log_dir) as (procs, endpoint):
                config = build_config(
                    mode="client", connect=[endpoint], multicast_scouting=False, env={}
                )
                with _Session(config) as session:
                    stack.wait_alive(session, stack.alive_keys(opts), procs)
                    log.info("services up on %s (%s)", endpoint, " ".join(client_args(endpoint)))
                    result = engine.run_replay(
                        session,
                        the_plan,
                        options,
                        collect_vehicles=collect,
                        should_stop=should_stop,
                    )
    else:
        config = request.zenoh_config if request.zenoh_config is not None else zenoh.Config()
        with _Session(config) as session:
            result = engine.run_replay(
                session, the_plan, options, collect_vehicles=collect, should_stop=should_stop
            )
    fresh = result.fresh_of(vehicle)
    summary = base_summary(request, recording, result.sent, fresh, result.frames, result.wall_s)
    if lane_vehicle != vehicle:
        summary["received"].update(
            {f"{name} (detector lane)": len(p) for name, p in result.fresh_of(lane_vehicle).items()}
        )
    summary.update(
        mode=f"{request.mode}, {'fast' if options.fast else 'paced'}",
        speed=None if options.fast else options.speed,
        skipped_live=the_plan.skipped_live,
        search_skipped_live=the_plan.search_skipped_live,
        timeouts={"required": result.timeouts_required, "optional": result.timeouts_optional},
        no_subscriber=result.unmatched,
    )
    if request.compare:
        # The detections come from the detector lane, everything else from the vehicle.
        outputs = {name: fresh.get(name, []) for name in OUTPUT_KEYS if name != "detection"}
        outputs["detection"] = result.fresh_of(lane_vehicle).get("detection", [])
        summary["compare"] = compare_with_recording(recording, outputs).to_dict()
    return summary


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
