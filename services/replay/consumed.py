"""What each live service consumed, in the order it consumed it: the feed of a replay.

Pure: read from a :class:`~services.replay.recording.Recording` (its index: the seqs of
the frames, never their pixels), no Zenoh. A latest-value
input (depth 1, ``schemas.io``) drops an unread message when a newer one arrives, and the
runner hands pending inputs over in table order, so the recorded (log-time) order is not
always what a service saw. The outputs say it, because each carries the seq it answers:

* tracker: a frame was processed iff a recorded ``track`` or ``camera/search`` names it.
  A detection it applied published at once a catch-up ``track`` on its newest frame,
  carrying the ``detection_seq``: it is fed right after that frame. Other detections
  (not found, or ignored: already tracking, frame not buffered) only move counters and
  keep their log-time place.
* detector: a search frame (raw frame with ``source=image``) was examined iff a recorded
  ``detection`` names it.
* ibvs: tracks are a FIFO, all fed. Each altitude goes right before the first track whose
  ``ibvs/status`` names it, or a later one, as handled (``altitude_seq``): the runner hands
  a pending altitude over before a pending track, so log times do not tell. A ``state``
  that changes "airborne" goes right before the first track stepped after it (or right
  after the last one stepped before it): ``ibvs/status`` names the stepped tracks.

Everything else keeps the recorded order. A recording without any output of a service
tells nothing of it: every input is fed, in log-time order; an altitude no status names
(after the last step, or a recording older than ``altitude_seq``) keeps its log-time place.
What no output says: whether a ``state`` that does not change "airborne", or a
``camera/info``, logged between a track and its answer was handed over before that track,
and likewise for the detector's altitude hint. A repeated camera/info changes nothing,
and neither does such a state: the ibvs's "now" (the step time of the delay compensation
and the idle hold) is the newest track or altitude stamp handled, never a state's.
"""

from __future__ import annotations

import bisect
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import schemas
from schemas import DecodeError, keys
from schemas.io import service_io
from schemas.messages import AIRBORNE
from services.replay.recording import Recorded, Recording


def decode_recorded(message: Recorded) -> Any:
    """The decoded message, or None when its payload does not decode."""
    try:
        return schemas.decode(message.payload, keys.spec_for(message.name).msg_type)
    except DecodeError:
        return None


def seq_of(message: Recorded) -> int | None:
    """The ``seq`` of a recorded message (None: undecodable or no seq); read when the file
    was indexed for a payload left in it."""
    if message.ref is not None:
        return message.ref.seq
    seq = getattr(decode_recorded(message), "seq", None)
    return seq if isinstance(seq, int) else None


@dataclass
class Feed:
    """The inputs of one service in the order it consumed them live.

    ``not_consumed`` counts, per key, recorded inputs the live service never saw
    (replaced unread on a latest-value subscription, or the run ended first).
    """

    service: str
    messages: list[Recorded] = field(default_factory=list)
    not_consumed: Counter[str] = field(default_factory=Counter)


def service_feed(recording: Recording, service: str, wanted: Iterable[str] | None = None) -> Feed:
    """The feed of ``service`` (see the module docstring).

    Parameters
    ----------
    recording : Recording
    service : str
        A row of the service table (``"tracker"``, ``"detector"``, ``"ibvs"``).
    wanted : iterable of str, optional
        The inputs the service's settings use (default: every input of its row);
        names outside its row are ignored.
    """
    io = service_io(service)
    chosen = None if wanted is None else set(wanted)
    names = [i.name for i in io.inputs if chosen is None or i.name in chosen]
    inputs = [m for m in recording.messages if m.name in names]
    feed = Feed(service)
    if not any(m.name in io.outputs for m in recording.messages):
        feed.messages = inputs
        return feed
    if service == "tracker":
        feed.messages = _tracker_feed(recording, inputs, feed.not_consumed)
    elif service == "detector":
        answered = {seq_of(m) for m in recording.by_name("detection")}
        feed.messages = _keep(
            inputs, ("camera/search", "camera/image"), answered, feed.not_consumed
        )
    elif service == "ibvs":
        feed.messages = _ibvs_feed(recording, inputs)
    else:
        feed.messages = inputs
    return feed


def _keep(
    inputs: list[Recorded], latest: tuple[str, ...], seen: set[int | None], dropped: Counter[str]
) -> list[Recorded]:
    """``inputs`` without the messages of keys ``latest`` whose seq is not in ``seen``.

    An undecodable one is kept: the live node dropped it too, counted, and so does replay.
    """
    out = []
    for m in inputs:
        if m.name in latest:
            seq = seq_of(m)
            if seq is not None and seq not in seen:
                dropped[m.name] += 1
                continue
        out.append(m)
    return out


def _tracker_feed(
    recording: Recording, inputs: list[Recorded], dropped: Counter[str]
) -> list[Recorded]:
    processed: set[int | None] = set()
    applied_after: dict[int, int] = {}  # detection seq -> frame after which it was applied
    for m in recording.messages:
        if m.name == "camera/search":  # a frame: its seq, not its pixels
            if (seq := seq_of(m)) is not None:
                processed.add(seq)
            continue
        msg = decode_recorded(m) if m.name == "track" else None
        if msg is None:
            continue
        processed.add(msg.seq)
        if msg.detection_seq >= 0:
            applied_after.setdefault(msg.detection_seq, msg.seq)
    frames = _keep(
        [m for m in inputs if m.name != "detection"], ("camera/image",), processed, dropped
    )
    after_frame: dict[int, list[Recorded]] = {}
    by_log: list[Recorded] = []
    for m in (m for m in inputs if m.name == "detection"):
        msg = decode_recorded(m)
        k = applied_after.get(msg.seq) if msg is not None and msg.found else None
        if k is not None and k in processed:
            after_frame.setdefault(k, []).append(m)
        else:
            by_log.append(m)
    out: list[Recorded] = []
    for m in _merge_by_log(frames, by_log):
        out.append(m)
        seq = seq_of(m) if m.name == "camera/image" else None
        if seq is not None:
            out += after_frame.pop(seq, [])
    for rest in after_frame.values():  # its frame is not in the file: by log time at the end
        out += rest
    return out


def _merge_by_log(a: list[Recorded], b: list[Recorded]) -> list[Recorded]:
    return sorted([*a, *b], key=lambda m: (m.log_time_ns, m.index))


def airborne_switches(messages: Iterable[Recorded]) -> dict[int, bool]:
    """File index -> new value, of each ``state`` that changes whether the vehicle is
    airborne (it starts on the ground)."""
    out, airborne = {}, False
    for m in messages:
        msg = decode_recorded(m) if m.name == "state" else None
        if msg is not None and (msg.flying_state in AIRBORNE) != airborne:
            airborne = not airborne
            out[m.index] = airborne
    return out


def _ibvs_feed(recording: Recording, inputs: list[Recorded]) -> list[Recorded]:
    """Log-time order, with each change of "airborne" and each altitude moved to where
    the steps say."""
    statuses = [(m.log_time_ns, decode_recorded(m)) for m in recording.by_name("ibvs/status")]
    steps = [(t, getattr(msg, "seq", None)) for t, msg in statuses]
    inputs = _place_altitudes([msg for _, msg in statuses if msg is not None], inputs)
    switches = airborne_switches(inputs)
    moved: list[tuple[Recorded, int, bool]] = []  # (state, track seq, before that track?)
    kept: list[Recorded] = []
    for m in inputs:
        if m.index in switches:
            seq = _switch_track(steps, m.log_time_ns, switches[m.index])
            if seq is not None:
                moved.append((m, seq, switches[m.index]))
                continue
        kept.append(m)
    for state, seq, before in moved:
        tracks = [i for i, m in enumerate(kept) if m.name == "track" and seq_of(m) == seq]
        if not tracks:
            at = next(
                (i for i, m in enumerate(kept) if m.log_time_ns > state.log_time_ns), len(kept)
            )
        else:
            at = tracks[0] if before else tracks[-1] + 1
        kept.insert(at, state)
    return kept


def _switch_track(
    steps: list[tuple[int, int | None]], log_time_ns: int, airborne: bool
) -> int | None:
    """The track a change of "airborne" logged at ``log_time_ns`` goes before (or after)."""
    if airborne:
        return next((seq for t, seq in steps if t > log_time_ns), None)
    before = [seq for t, seq in steps if t < log_time_ns]
    return before[-1] if before else None


def _place_altitudes(statuses: list[Any], inputs: list[Recorded]) -> list[Recorded]:
    """Each altitude right before the first stepped track whose status names it (or a later
    one) as handled; one no status names (or undecodable) keeps its log-time place."""
    handled: list[int] = []  # running max of the altitude seqs named, in step order
    steps: list[tuple[int, int]] = []  # (track seq, n-th step of that seq)
    occurrence: Counter[int] = Counter()
    for st in statuses:
        handled.append(max(st.altitude_seq, handled[-1] if handled else -1))
        steps.append((st.seq, occurrence[st.seq]))
        occurrence[st.seq] += 1
    before: dict[tuple[int, int], list[Recorded]] = {}  # in recorded order
    kept: list[Recorded] = []
    for m in inputs:
        seq = seq_of(m) if m.name == "altitude" else None
        i = len(handled) if seq is None else bisect.bisect_left(handled, seq)
        if i < len(handled):
            before.setdefault(steps[i], []).append(m)
        else:
            kept.append(m)
    if not before:
        return inputs
    out: list[Recorded] = []
    seen: Counter[int] = Counter()
    for m in kept:
        seq = seq_of(m) if m.name == "track" else None
        if seq is not None:
            out += before.pop((seq, seen[seq]), [])
            seen[seq] += 1
        out.append(m)
    for m in (m for rest in before.values() for m in rest):  # its track is not in the file
        at = next((i for i, o in enumerate(out) if o.log_time_ns > m.log_time_ns), len(out))
        out.insert(at, m)
    return out
