"""What a replay sends, in which order, and what each send must be answered by.

Pure: built from a :class:`~services.replay.recording.Recording`, no Zenoh.

Plain replay sends the selected inputs in log-time order. Each ``camera/image``
step carries its *expectations*: the outputs the services must have produced
for that frame before the next step is sent in ``--fast`` mode (flow control,
so nothing is dropped by the services' latest-value subscriptions): one
``track`` with the frame's seq (the tracker publishes one per frame it
processes; required), and ``ibvs/status`` / ``cmd/velocity`` with that seq when
the recording shows the ibvs stepped on it live (optional: waited for with a
shorter timeout, since a changed system may legitimately not step).

Compare mode (``--compare``) reproduces what each service *consumed* live, so
that unchanged services compute the same outputs (they decide from message
stamps; docs/architecture.md §4.2). The recording's own outputs say what that was:

* Frames the tracker skipped live (its ``camera/image`` subscription keeps the
  newest frame only, so a recorded frame with no recorded ``track`` was never
  processed) are not sent: processing them would change the Median Flow
  sequence and the catch-up buffer. They are counted (``skipped_live``).
* The recorded ``detection`` messages are sent to the tracker as inputs (the
  detector ran on the ground, its answer arrived some frames later). A
  detection the tracker used produced a ``track`` at once, on the newest frame
  it had buffered, carrying ``detection_seq``: the first recorded track with
  that ``detection_seq`` names the frame after which the tracker applied it,
  and the detection is sent right after that frame (after its track came
  back). Detections it ignored (not found, already tracking, frame no longer
  buffered) change nothing and are sent in log-time order.
* A ``state`` that makes the vehicle airborne (or grounded) decides from
  which track on the ibvs steps (or stops); it is sent right before the frame
  of the first ``ibvs/status`` recorded after it (right after the frame of the
  last one recorded before it), after a short settle so the ibvs has finished
  the tracks before.
* The freshly computed detections are compared on their own lane: the
  recorded ``camera/search`` frames go to a detector started under a separate
  vehicle name (:func:`detector_vehicle`), one at a time, each waiting for its
  ``detection``, so the detector (a pure function of the search frame) is
  checked frame by frame without feeding the tracker twice. Search frames
  with no recorded detection (the detector skipped them live, or the run
  ended first) are not sent (``search_skipped_live``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any

import schemas
from schemas import DecodeError, keys
from services.replay.recording import Recorded, Recording

#: Outputs the comparison covers (``camera/search`` too: the tracker's search frames).
OUTPUT_KEYS = ("detection", "track", "ibvs/status", "cmd/velocity", "camera/search")

#: Vehicle-state values in which the ibvs steps (``services.ibvs.service.AIRBORNE``).
AIRBORNE = ("hovering", "flying")

#: Settle before a state that changes whether the ibvs steps (s): lets the ibvs
#: finish the tracks already sent, which it answers with nothing while grounded.
STATE_SETTLE_S = 0.05


def detector_vehicle(vehicle: str) -> str:
    """The vehicle name of the compare-mode detector lane (``bebop1`` -> ``bebop1.replay``)."""
    return keys.check_name(f"{vehicle}.replay")


@dataclass(frozen=True)
class Expectation:
    """An answer a step waits for: ``count`` messages of (``name``, ``seq``) on ``vehicle``.

    ``count`` is cumulative: at least that many fresh messages with this key and
    seq must have arrived (a frame's track, then the catch-up track of a
    detection applied after it, make two).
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
    moved: Counter[str] = field(default_factory=Counter)

    def sent_counts(self) -> Counter[str]:
        return Counter(s.message.name for s in (*self.main, *self.detector))

    def frames(self) -> int:
        return sum(1 for s in self.main if s.message.name == "camera/image")


def decode_recorded(message: Recorded) -> Any:
    """The decoded message, or None when its payload does not decode (it is sent anyway)."""
    try:
        return schemas.decode(message.payload, keys.spec_for(message.name).msg_type)
    except DecodeError:
        return None


def build_plan(recording: Recording, names: tuple[str, ...], *, compare: bool) -> Plan:
    """The steps of one replay (see the module docstring).

    Parameters
    ----------
    recording : Recording
    names : tuple of str
        Input keys to send (``recording.select_keys``).
    compare : bool
        Build the compare-mode plan.

    Raises
    ------
    ValueError
        If ``names`` is empty, the recording holds none of them, or compare
        mode finds no recorded output to compare with.
    """
    if not names:
        raise ValueError("names: no input keys selected")
    inputs = [m for m in recording.messages if m.name in names]
    if not inputs:
        raise ValueError(f"{recording.path}: no input messages ({', '.join(names)}) to replay")
    outputs = _Outputs(recording)
    if compare and not outputs.any():
        raise ValueError(f"{recording.path}: no recorded outputs ({', '.join(OUTPUT_KEYS)}) "
                         "to compare with")  # fmt: skip
    vehicle = recording.vehicle
    plan = Plan(main=[])
    for m in inputs:
        msg = decode_recorded(m)
        if m.name != "camera/image":
            plan.main.append(Step(m, m.key_expr, getattr(msg, "seq", None)))
            continue
        seq = None if msg is None else int(msg.seq)
        if compare and outputs.tracks and seq is not None and seq not in outputs.processed:
            plan.skipped_live += 1
            continue
        plan.main.append(Step(m, m.key_expr, seq, _frame_expectations(seq, outputs, vehicle)))
    if compare:
        _place_detections(plan, recording, outputs)
        _place_states(plan, outputs)
        plan.detector = _detector_lane(recording, plan)
    else:
        _settle_states(plan)
    return plan


class _Outputs:
    """What the recording says the services produced, indexed by frame seq."""

    def __init__(self, recording: Recording) -> None:
        self.tracks: list[tuple[Recorded, Any]] = []
        self.track_count: Counter[int] = Counter()
        self.ibvs_count: Counter[int] = Counter()
        self.velocity_count: Counter[int] = Counter()
        self.ibvs_log: list[tuple[int, int]] = []  # (log time, seq) of each ibvs/status
        self.detection_applied_after: dict[int, int] = {}  # detection seq -> frame seq
        self.names = recording.names()
        # Frames the tracker processed live: a track or a search frame names them (the
        # recorder may have missed the very first track while its route was set up).
        self.processed: set[int] = set()
        for m in recording.messages:
            if m.name not in ("track", "ibvs/status", "cmd/velocity", "camera/search"):
                continue
            msg = decode_recorded(m)
            if msg is None:
                continue
            if m.name in ("track", "camera/search"):
                self.processed.add(msg.seq)
            if m.name == "camera/search":
                continue
            if m.name == "track":
                self.tracks.append((m, msg))
                self.track_count[msg.seq] += 1
                if msg.detection_seq >= 0:
                    self.detection_applied_after.setdefault(msg.detection_seq, msg.seq)
            elif m.name == "ibvs/status":
                self.ibvs_count[msg.seq] += 1
                self.ibvs_log.append((m.log_time_ns, msg.seq))
            else:
                self.velocity_count[msg.seq] += 1

    def any(self) -> bool:
        return any(n in self.names for n in OUTPUT_KEYS)


def _frame_expectations(
    seq: int | None, outputs: _Outputs, vehicle: str
) -> tuple[Expectation, ...]:
    if seq is None:
        return ()  # an undecodable frame: the tracker drops it, nothing to wait for
    expect = [Expectation("track", seq, 1, True, vehicle)]
    if outputs.ibvs_count[seq]:
        expect.append(Expectation("ibvs/status", seq, 1, False, vehicle))
    if outputs.velocity_count[seq]:
        expect.append(Expectation("cmd/velocity", seq, 1, False, vehicle))
    return tuple(expect)


def _place_detections(plan: Plan, recording: Recording, outputs: _Outputs) -> None:
    """Insert the recorded detections: applied ones after their frame, others by log time."""
    frame_index = {s.seq: i for i, s in enumerate(plan.main) if s.message.name == "camera/image"}
    inserts: list[tuple[int, int, Step]] = []  # (position, order, step)
    for order, m in enumerate(recording.by_name("detection")):
        msg = decode_recorded(m)
        after = None
        if msg is not None and msg.found:
            after = outputs.detection_applied_after.get(msg.seq)
        if after is not None and after in frame_index:
            k = after
            n_track = outputs.track_count[k]
            expect = [Expectation("track", k, n_track, False, recording.vehicle)]
            if outputs.ibvs_count[k] >= 2:
                expect.append(Expectation("ibvs/status", k, 2, False, recording.vehicle))
            if outputs.velocity_count[k] >= 2:
                expect.append(Expectation("cmd/velocity", k, 2, False, recording.vehicle))
            step = Step(m, m.key_expr, msg.seq, tuple(expect))
            inserts.append((frame_index[k] + 1, order, step))
            plan.moved["detection"] += 1
        else:
            seq = None if msg is None else msg.seq
            pos = _position_by_log_time(plan.main, m.log_time_ns)
            inserts.append((pos, order, Step(m, m.key_expr, seq)))
    # Insert from the back so earlier positions stay valid; equal positions keep order.
    for pos, _, step in sorted(inserts, key=lambda t: (t[0], t[1]), reverse=True):
        plan.main.insert(pos, step)


def _position_by_log_time(steps: list[Step], log_time_ns: int) -> int:
    """Index after the last step logged at or before ``log_time_ns``."""
    pos = 0
    for i, s in enumerate(steps):
        if s.message.log_time_ns <= log_time_ns:
            pos = i + 1
    return pos


def _place_states(plan: Plan, outputs: _Outputs) -> None:
    """Move each change of "airborne" to the frame where the ibvs started or stopped stepping.

    Becoming airborne: right before the frame of the first ``ibvs/status``
    recorded after the state. Leaving the air: right before the first frame
    after the last ``ibvs/status`` recorded before it. Other states keep their
    log-time place.
    """
    airborne = False
    kept: list[Step] = []
    moving: list[tuple[Step, int]] = []  # (state, seq of the frame it goes before)
    for step in plan.main:
        if step.message.name == "state":
            msg = decode_recorded(step.message)
            if msg is not None and (msg.flying_state in AIRBORNE) != airborne:
                airborne = not airborne
                step = replace(step, settle_s=STATE_SETTLE_S)
                t = step.message.log_time_ns
                if airborne:
                    before = next((seq for lt, seq in outputs.ibvs_log if lt > t), None)
                else:
                    last = [seq for lt, seq in outputs.ibvs_log if lt < t]
                    before = last[-1] + 1 if last else None
                if before is not None:
                    moving.append((step, before))
                    continue
        kept.append(step)
    for step, seq in moving:
        by_log = _position_by_log_time(kept, step.message.log_time_ns)
        at = next((j for j, s in enumerate(kept) if s.message.name == "camera/image"
                   and s.seq is not None and s.seq >= seq), by_log)  # fmt: skip
        kept.insert(at, step)
        plan.moved["state"] += int(at != by_log)
    plan.main[:] = kept


def _settle_states(plan: Plan) -> None:
    plan.main[:] = [replace(s, settle_s=STATE_SETTLE_S) if s.message.name == "state" else s
                    for s in plan.main]


def _detector_lane(recording: Recording, plan: Plan) -> list[Step]:
    """Recorded search frames, moved to the detector lane's vehicle, each awaiting its answer.

    A search frame with no recorded detection was never examined live (the
    detector keeps the newest frame only, or the run ended first): not sent.
    """
    lane_vehicle = detector_vehicle(recording.vehicle)
    key = keys.key_expr("camera/search", lane_vehicle)
    answered = {getattr(decode_recorded(m), "seq", None) for m in recording.by_name("detection")}
    steps = []
    for m in recording.by_name("camera/search"):
        msg = decode_recorded(m)
        seq = None if msg is None else int(msg.seq)
        if seq is not None and seq not in answered:
            plan.search_skipped_live += 1
            continue
        expect = () if seq is None else (Expectation("detection", seq, 1, True, lane_vehicle),)
        steps.append(Step(m, key, seq, expect))
    return steps
