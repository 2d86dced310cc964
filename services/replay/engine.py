"""The Zenoh side of a replay: publish the recorded bytes, pace them, collect the outputs.

Every step of a :class:`~services.replay.plan.Plan` is published with its
original payload bytes on its key, from one session, in plan order, with
congestion control BLOCK (a replay never drops what it sends) and to remote
subscribers only (the replay's own collector never hears itself).

Pacing: with ``speed`` X the step logged at ``t`` is sent at ``(t - t0) / X``
after the start. With ``fast``, a step is sent as soon as the outputs the
previous steps expect have arrived (flow control; ``plan.Expectation``): the
tracker's ``track`` for each frame (required, ``frame_timeout_s``), the
ibvs's answers where the recording has them (optional, ``output_timeout_s``;
after ``give_up_after`` optional timeouts in a row the replay stops waiting
for optional answers), and, when the detector shares the vehicle
(``wait_detections``), the ``detection`` for every search frame the tracker
has sent so far. A wait that times out is counted, never fatal. The
compare-mode detector lane runs on its own thread, one search frame at a time.

Each lane reads the payloads it sends as it goes (``recording.PayloadReader``).
Outputs (``recording.OUTPUT_KEYS``) are collected on a subscriber
whose callback only appends bytes; they are decoded on the replay's threads, and the
large ones kept condensed (``compare.condense``).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import zenoh

import schemas
from schemas import DecodeError, keys
from services.replay.compare import Condensed, condense
from services.replay.plan import Expectation, Plan, Step
from services.replay.recording import OUTPUT_KEYS, PayloadReader, ReplayError


@dataclass(frozen=True)
class ReplayOptions:
    """How a replay is paced.

    Attributes
    ----------
    speed : float
        Time scale of the recorded log times (2: twice as fast). Ignored with ``fast``.
    fast : bool
        Flow control instead of the clock (see the module docstring).
    frame_timeout_s : float
        Longest wait for a required answer (a frame's track, a search frame's detection).
    output_timeout_s : float
        Longest wait for an optional answer (the ibvs on a frame).
    give_up_after : int
        Optional timeouts in a row after which optional answers are no longer awaited.
    wait_detections : bool
        In ``fast`` mode, also wait for the detector's answer to each search frame.
    quiet_s, drain_s : float
        After the last step, collect until nothing arrived for ``quiet_s``, at most ``drain_s``.
    match_timeout_s : float
        Longest wait for the first publisher to see a subscriber before sending.
    """

    speed: float = 1.0
    fast: bool = False
    frame_timeout_s: float = 5.0
    output_timeout_s: float = 0.5
    give_up_after: int = 3
    wait_detections: bool = False
    quiet_s: float = 0.3
    drain_s: float = 3.0
    match_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        if not (self.speed > 0 and self.speed < float("inf")):
            raise ValueError(f"speed: must be a positive number, got {self.speed}")
        for name in ("frame_timeout_s", "output_timeout_s", "quiet_s", "drain_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        if self.give_up_after < 1:
            raise ValueError(f"give_up_after: must be >= 1, got {self.give_up_after}")


@dataclass
class ReplayResult:
    """What a replay sent and collected."""

    sent: Counter[str] = field(default_factory=Counter)
    frames: int = 0
    wall_s: float = 0.0
    recorded_s: float = 0.0
    timeouts_required: int = 0
    timeouts_optional: int = 0
    stopped_waiting_optional: bool = False
    unmatched: bool = False
    fresh: dict[tuple[str, str], list[bytes | Condensed]] = field(default_factory=dict)

    def fresh_of(self, vehicle: str) -> dict[str, list[bytes | Condensed]]:
        """Collected payloads of one vehicle, by key name."""
        return {name: p for (veh, name), p in self.fresh.items() if veh == vehicle}


class Collector:
    """Outputs heard on the bus: bytes appended by the Zenoh callback, decoded on demand."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._inbox: list[tuple[str, bytes]] = []
        self._absorb_lock = threading.Lock()
        self.payloads: dict[tuple[str, str], list[bytes | Condensed]] = {}
        self.counts: Counter[tuple[str, str, int]] = Counter()  # (vehicle, name, seq)
        self.last_arrival_s = time.monotonic()

    def on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh thread: copy and append only.
        if sample.kind != zenoh.SampleKind.PUT:
            return
        item = (str(sample.key_expr), sample.payload.to_bytes())
        with self._cond:
            self._inbox.append(item)
            self.last_arrival_s = time.monotonic()
            self._cond.notify_all()

    def absorb(self) -> None:
        """Decode what arrived since the last call (any thread)."""
        with self._absorb_lock:
            with self._cond:
                items, self._inbox = self._inbox, []
            for key, payload in items:
                try:
                    vehicle, spec = keys.spec_for_key_expr(key)
                except ValueError:
                    continue
                if spec.name not in OUTPUT_KEYS:
                    continue
                kept = condense(spec.name, payload)  # a search JPEG: its digest and fields
                self.payloads.setdefault((vehicle, spec.name), []).append(kept)
                try:
                    msg = schemas.decode(payload, spec.msg_type)
                except DecodeError:
                    continue
                seq = getattr(msg, "seq", None)
                if isinstance(seq, int):
                    self.counts[(vehicle, spec.name, seq)] += 1

    def satisfied(self, e: Expectation) -> bool:
        return self.counts[(e.vehicle, e.name, e.seq)] >= e.count

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Absorb and test ``predicate`` until it holds or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.absorb()
            if predicate():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            with self._cond:
                if not self._inbox:
                    self._cond.wait(min(remaining, 0.05))

    def wait_quiet(self, quiet_s: float, max_s: float) -> None:
        """Wait until nothing arrived for ``quiet_s`` (at most ``max_s``)."""
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            with self._cond:
                idle = time.monotonic() - self.last_arrival_s
            if idle >= quiet_s:
                break
            time.sleep(min(quiet_s - idle, deadline - time.monotonic(), 0.05) + 1e-3)
        self.absorb()


class _Waiter:
    """Flow control of one lane: the expectations still open and the timeout counters."""

    def __init__(
        self,
        collector: Collector,
        options: ReplayOptions,
        result: ReplayResult,
        lock: threading.Lock,
    ) -> None:
        self.collector, self.options, self.result, self._lock = collector, options, result, lock
        self.pending: list[Expectation] = []
        self._optional_misses = 0

    def add(self, expectations: Iterable[Expectation]) -> None:
        self.pending.extend(expectations)

    def settle(self, extra: Callable[[], list[Expectation]] | None = None) -> None:
        """Wait for every open expectation (and those ``extra`` finds), counting timeouts."""
        while True:
            if extra is not None:
                self.pending.extend(extra())
            if not self.pending:
                return
            required = [e for e in self.pending if e.required]
            optional = [e for e in self.pending if not e.required]
            if self.result.stopped_waiting_optional:
                optional = []
            if required and not self._wait_all(required, self.options.frame_timeout_s):
                with self._lock:
                    self.result.timeouts_required += self._open_count(required)
            if optional:
                if self._wait_all(optional, self.options.output_timeout_s):
                    self._optional_misses = 0
                else:
                    self._missed_optional(self._open_count(optional))
            self.pending.clear()
            if extra is None:
                return

    def _wait_all(self, expectations: list[Expectation], timeout_s: float) -> bool:
        c = self.collector
        return c.wait_until(lambda: all(c.satisfied(e) for e in expectations), timeout_s)

    def _open_count(self, expectations: list[Expectation]) -> int:
        return sum(not self.collector.satisfied(e) for e in expectations)

    def _missed_optional(self, n: int) -> None:
        with self._lock:
            self.result.timeouts_optional += n
            self._optional_misses += 1
            if self._optional_misses >= self.options.give_up_after:
                self.result.stopped_waiting_optional = True


def run_replay(
    session: zenoh.Session,
    plan: Plan,
    options: ReplayOptions,
    *,
    collect_vehicles: Iterable[str],
    should_stop: Callable[[], bool] = lambda: False,
) -> ReplayResult:
    """Send every step of ``plan`` and collect the outputs of ``collect_vehicles``."""
    result = ReplayResult()
    collector = Collector()
    lock = threading.Lock()
    declared: list[zenoh.Publisher | zenoh.Subscriber] = []
    try:
        for vehicle in dict.fromkeys(collect_vehicles):
            declared.append(
                session.declare_subscriber(
                    keys.vehicle_wildcard(vehicle),
                    collector.on_sample,
                    allowed_origin=zenoh.Locality.REMOTE,
                )
            )
        publishers: dict[str, zenoh.Publisher] = {}
        for step in (*plan.main, *plan.detector):
            if step.key_expr not in publishers:
                publishers[step.key_expr] = session.declare_publisher(
                    step.key_expr,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                    allowed_destination=zenoh.Locality.REMOTE,
                )
                declared.append(publishers[step.key_expr])
        result.unmatched = not _wait_matched(publishers, plan, options.match_timeout_s)
        start = time.monotonic()
        lane = None
        lane_failed: list[Exception] = []
        main_failed = threading.Event()
        if plan.detector:
            lane = threading.Thread(
                target=_run_lane,
                name="replay-detector",
                daemon=True,
                args=(plan.detector, publishers, collector, options, result, lock),
                kwargs={
                    "should_stop": lambda: should_stop() or main_failed.is_set(),
                    "failed": lane_failed,
                },
            )
            lane.start()
        try:
            _run_main(plan.main, publishers, collector, options, result, lock, should_stop)
        except ReplayError:  # a payload that could not be read again: the caller says why
            main_failed.set()
            raise
        finally:
            if lane is not None:
                lane.join()
        if lane_failed:
            raise lane_failed[0]
        collector.wait_quiet(options.quiet_s, options.drain_s)
        result.wall_s = time.monotonic() - start
    finally:
        for entity in reversed(declared):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
    result.frames = plan.frames()
    if plan.main:
        result.recorded_s = (
            plan.main[-1].message.log_time_ns - plan.main[0].message.log_time_ns
        ) / 1e9
    collector.absorb()
    result.fresh = {k: list(v) for k, v in collector.payloads.items()}
    return result


def _wait_matched(publishers: dict[str, zenoh.Publisher], plan: Plan, timeout_s: float) -> bool:
    """Wait until the first key of each lane has a subscriber (routes are declared)."""
    firsts = {lane[0].key_expr for lane in (plan.main, plan.detector) if lane}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(publishers[k].matching_status for k in firsts):
            return True
        time.sleep(0.02)
    return False


def _run_main(
    steps: list[Step],
    publishers: dict[str, zenoh.Publisher],
    collector: Collector,
    options: ReplayOptions,
    result: ReplayResult,
    lock: threading.Lock,
    should_stop: Callable[[], bool],
) -> None:
    waiter = _Waiter(collector, options, result, lock)
    answered_search: set[tuple[str, int]] = set()

    def search_answers() -> list[Expectation]:
        # Every search frame the tracker sent so far must get its detection before moving on.
        out = []
        for (vehicle, name, seq), n in list(collector.counts.items()):
            if name == "camera/search" and (vehicle, seq) not in answered_search:
                answered_search.add((vehicle, seq))
                out.append(Expectation("detection", seq, n, True, vehicle))
        return out

    extra = search_answers if options.fast and options.wait_detections else None
    start, log0 = time.monotonic(), steps[0].message.log_time_ns if steps else 0
    with PayloadReader() as reader:
        for step in steps:
            if should_stop():
                return
            payload = reader.payload(step.message)  # read before the wait: it is due then
            if options.fast:
                waiter.settle(extra)
                if step.settle_s > 0:
                    time.sleep(step.settle_s)
            else:
                due = start + (step.message.log_time_ns - log0) / 1e9 / options.speed
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            publishers[step.key_expr].put(payload)
            with lock:
                result.sent[step.message.name] += 1
            if options.fast:
                waiter.add(step.expect)
    if options.fast:
        waiter.settle(extra)


def _run_lane(
    steps: list[Step],
    publishers: dict[str, zenoh.Publisher],
    collector: Collector,
    options: ReplayOptions,
    result: ReplayResult,
    lock: threading.Lock,
    *,
    should_stop: Callable[[], bool],
    failed: list[Exception],
) -> None:
    # One search frame at a time: the detector keeps only the newest, so never two in flight.
    waiter = _Waiter(collector, options, result, lock)
    with PayloadReader() as reader:
        for step in steps:
            if should_stop():
                return
            try:
                payload = reader.payload(step.message)
            except ReplayError as exc:
                failed.append(exc)
                return
            publishers[step.key_expr].put(payload)
            with lock:
                result.sent[f"{step.message.name} (detector lane)"] += 1
            waiter.add(step.expect)
            waiter.settle()
