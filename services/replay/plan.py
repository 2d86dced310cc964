"""``--processes`` and ``--bus``: what is published, in which order, and what each step awaits.

Pure: built from a :class:`~services.replay.recording.Recording`, no Zenoh.

Plain replay publishes the selected inputs in log-time order. With ``--compare`` the
main lane (the tracker's and the ibvs's inputs) is what the live services consumed
(:mod:`services.replay.consumed`): the tracker's feed, with the ibvs's inputs placed
where they came among its tracks (a track answers the frame of the same seq). The
detector, which the tracker would otherwise feed afresh, gets the recorded search
frames on a lane of its own, under :func:`detector_vehicle`.

Over a bus nothing is lock-step, so each frame step carries *expectations*, the
outputs to wait for in ``--fast`` mode before the next step (``track`` required, the
ibvs's answers optional; after an applied detection, its catch-up track), and a state
that changes whether the ibvs steps waits :data:`STATE_SETTLE_S` first, so the ibvs has
finished the tracks before it; a frame after the ibvs's own inputs waits
:data:`INPUT_SETTLE_S`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from schemas import keys
from services.replay.consumed import airborne_switches, seq_of, service_feed
from services.replay.recording import OUTPUT_KEYS, Recorded, Recording

#: Pause before a state (s): the ibvs finishes the tracks already sent (it answers none
#: of them while grounded, so there is nothing to wait for instead).
STATE_SETTLE_S = 0.05


#: Pause before a frame that follows inputs of the ibvs (s): they reach it before the
#: frame's track does, as the recording says they did (no answer says they have).
INPUT_SETTLE_S = 0.02


def detector_vehicle(vehicle: str) -> str:
    """The vehicle name of the compare-mode detector lane (``bebop1`` -> ``bebop1.replay``)."""
    return keys.check_name(f"{vehicle}.replay")


@dataclass(frozen=True)
class Expectation:
    """An answer a step waits for: ``count`` messages of (``name``, ``seq``) on ``vehicle``.

    ``count`` is cumulative: a frame's track, then the catch-up track of a detection
    applied after it, make two.
    """

    name: str
    seq: int
    count: int
    required: bool
    vehicle: str


@dataclass(frozen=True)
class Step:
    """Publish ``message.payload`` on ``key_expr`` (its original key unless a lane moved it)."""

    message: Recorded
    key_expr: str
    seq: int | None = None
    expect: tuple[Expectation, ...] = ()
    settle_s: float = 0.0


@dataclass
class Plan:
    """The main lane (tracker and ibvs inputs) and, in compare mode, the detector lane."""

    main: list[Step]
    detector: list[Step] = field(default_factory=list)
    skipped_live: int = 0
    search_skipped_live: int = 0

    def frames(self) -> int:
        return sum(1 for s in self.main if s.message.name == "camera/image")


def build_plan(recording: Recording, names: tuple[str, ...], *, compare: bool) -> Plan:
    """The steps of one replay over a bus (see the module docstring).

    Raises
    ------
    ValueError
        If ``names`` is empty, the recording holds none of them, or compare mode
        finds no recorded output to compare with.
    """
    if not names:
        raise ValueError("names: no input keys selected")
    if not any(m.name in names for m in recording.messages):
        raise ValueError(f"{recording.path}: no input messages ({', '.join(names)}) to replay")
    if compare and not recording.names() & set(OUTPUT_KEYS):
        raise ValueError(
            f"{recording.path}: no recorded outputs ({', '.join(OUTPUT_KEYS)}) to compare with"
        )
    counts = Counter((m.name, seq_of(m)) for m in recording.messages if m.name in OUTPUT_KEYS)
    switches = airborne_switches(recording.by_name("state"))
    if not compare:
        return Plan(
            [
                _step(m, recording.vehicle, counts, switches)
                for m in recording.messages
                if m.name in names
            ]
        )
    tracker = service_feed(recording, "tracker", ("detection", *names))
    ibvs = service_feed(recording, "ibvs", ("track", *names)).messages
    pending = iter(ibvs)
    answered = {seq_of(m) for m in ibvs if m.name == "track"}
    main: list[Step] = []
    frame: int | None = None
    before = 0
    for m in tracker.messages:
        if m.name == "camera/image" and (seq := seq_of(m)) is not None:
            frame, before = seq, len(main)
            for other in pending if seq in answered else ():
                # The ibvs's inputs that came before this frame's track.
                if other.name == "track" and seq_of(other) == seq:
                    break
                if other.name != "track" and other.name in names:
                    main.append(_step(other, recording.vehicle, counts, switches))
        step = _step(m, recording.vehicle, counts, switches)
        if m.name == "camera/image" and len(main) > before:
            step = replace(step, settle_s=INPUT_SETTLE_S)
        if m.name == "detection" and frame is not None and counts[("track", frame)] > 1:
            step = replace(step, expect=_catch_up(frame, recording.vehicle, counts))
        main.append(step)
    main += [
        _step(m, recording.vehicle, counts, switches)
        for m in pending
        if m.name != "track" and m.name in names
    ]
    detector = service_feed(recording, "detector", ["camera/search"])
    lane = detector_vehicle(recording.vehicle)
    key = keys.key_expr("camera/search", lane)
    lane_steps = []
    for m in detector.messages:
        seq = seq_of(m)
        expect = () if seq is None else (Expectation("detection", seq, 1, True, lane),)
        lane_steps.append(Step(m, key, seq, expect))
    return Plan(
        main,
        lane_steps,
        tracker.not_consumed["camera/image"],
        detector.not_consumed["camera/search"],
    )


def _catch_up(
    frame: int, vehicle: str, counts: Counter[tuple[str, int | None]]
) -> tuple[Expectation, ...]:
    """A detection applied after ``frame``: its catch-up track (and the ibvs's answers) come
    before the next frame is sent, which could otherwise overtake it on another key."""
    return tuple(
        Expectation(name, frame, counts[(name, frame)], False, vehicle)
        for name in ("track", "ibvs/status", "cmd/velocity")
        if counts[(name, frame)]
    )


def _step(
    m: Recorded, vehicle: str, counts: Counter[tuple[str, int | None]], switches: Mapping[int, bool]
) -> Step:
    """One step; a frame awaits its track (and the ibvs's answers the recording has)."""
    seq = seq_of(m)
    if m.name == "state":
        return Step(m, m.key_expr, None, settle_s=STATE_SETTLE_S if m.index in switches else 0.0)
    if m.name != "camera/image" or seq is None:
        return Step(m, m.key_expr, seq)
    expect = [Expectation("track", seq, 1, True, vehicle)]
    expect += [
        Expectation(name, seq, 1, False, vehicle)
        for name in ("ibvs/status", "cmd/velocity")
        if counts[(name, seq)]
    ]
    return Step(m, m.key_expr, seq, tuple(expect))
