"""``--processes``: a router and the services a recording is replayed through.

The router and the tracker, detector and ibvs are started as processes with
``services.launch`` (the same command lines as ``helipad up``), on a free
loopback port, scouting off; the bridge is not started: the recording plays
its part. In compare mode the detector runs under the detector-lane vehicle
(``plan.detector_vehicle``), so it answers the recorded search frames and not
the tracker's. The children inherit this environment, so
``HELIPAD_TRACKER_*`` variables reach the tracker (a deliberate change to
compare against).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import zenoh

from helipad.pad import DEFAULT_PAD
from schemas import keys
from services.launch import RunOptions, ServiceSpec, Stack, service_specs
from services.replay.recording import REPLAYED


@dataclass(frozen=True)
class StackOptions:
    """What to start: the vehicle, the detector's vehicle, the pad, the services' log level."""

    vehicle: str
    detector_vehicle: str
    pad: str = DEFAULT_PAD
    log_level: str = "INFO"


def replay_specs(opts: StackOptions) -> list[ServiceSpec]:
    """The tracker, detector and ibvs of ``helipad up``, the detector on its own vehicle."""
    out = []
    for name in REPLAYED:
        run = RunOptions(vehicle=_vehicle_of(name, opts), pad=opts.pad, log_level=opts.log_level)
        out += [spec for spec in service_specs(run) if spec.name == name]
    return out


def _vehicle_of(service: str, opts: StackOptions) -> str:
    return opts.detector_vehicle if service == "detector" else opts.vehicle


def alive_keys(opts: StackOptions) -> list[str]:
    """The liveliness tokens the started services hold."""
    return [keys.alive_key(_vehicle_of(name, opts), name) for name in REPLAYED]


@contextlib.contextmanager
def started(opts: StackOptions, log_dir: Path) -> Iterator[tuple[Stack, str]]:
    """Start the router and the services; yields the stack and the router's endpoint."""
    with Stack(log_dir) as stack:
        endpoint = stack.start_router("router")
        for spec in replay_specs(opts):
            stack.start_service(spec, endpoint)
        yield stack, endpoint


def wait_alive(
    session: zenoh.Session, tokens: list[str], stack: Stack, timeout_s: float = 30.0
) -> None:
    """Wait until every liveliness token in ``tokens`` is seen.

    Raises
    ------
    RuntimeError
        Naming a service that exited (and its log) or the tokens still missing.
    """
    seen: set[str] = set()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.add(str(sample.key_expr))

    subs = [session.liveliness().declare_subscriber(t, on_token, history=True) for t in tokens]
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if seen >= set(tokens):
                return
            if dead := stack.exited():
                names = ", ".join(
                    f"{p.name} (exit {p.popen.returncode}, log {p.log_path})" for p in dead
                )
                raise RuntimeError(f"exited before the replay started: {names}")
            time.sleep(0.05)
        missing = sorted(set(tokens) - seen)
        raise RuntimeError(f"no liveliness token after {timeout_s} s: {', '.join(missing)}")
    finally:
        for sub in subs:
            sub.undeclare()
