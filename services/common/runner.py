"""The service runner: settings, logging, signals, one Zenoh session, guaranteed close.

A service is a class built as ``Cls(node, settings)`` with one ``on_<input>`` method
per input of its row in the service table (:mod:`schemas.io`); its module is::

    def run(node: Node, settings: TrackerSettings) -> None:
        serve(node, TrackerService(node, settings), TrackerService.IO)

    def main(argv=None) -> int:
        return run_service("tracker", run, TrackerSettings, argv)

``run_service`` parses the standard Zenoh flags and the settings flags, sets up
logging, opens one session (:class:`ZenohNode`), turns SIGINT/SIGTERM into
``node.stop()``, logs a status line with the counters every ``status_period_s``,
runs the logic, and always closes the session (a session left open keeps a
non-daemon Zenoh thread alive and hangs the interpreter at exit). :func:`serve`
subscribes per the table, declares the liveliness token
``helipad/<vehicle>/alive/<service>`` once the service is ready, and hands
messages to the handlers in table order.

Zenoh callbacks here only push bytes into a bounded channel; decoding and
everything else happen on the service's own thread.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from types import FrameType
from typing import Any, TypeVar

import zenoh

from schemas.io import ALL_KEYS, UNBOUNDED, Input, ServiceIO
from schemas.keys import spec_for_key_expr, vehicle_wildcard
from services.common.channels import WAIT_SLICE_S, Channel
from services.common.node import AliveWatch, Node, RawSample, _Receiver
from services.common.settings import ServiceSettings, add_settings_args, settings_from_args
from services.common.zenoh_config import add_zenoh_args, config_from_args

S = TypeVar("S", bound=ServiceSettings)

#: Exit codes of ``run_service``.
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class ServiceStartError(RuntimeError):
    """A service cannot start for a reason its user can fix (a port in use, say).

    ``run_service`` logs its message alone, without a traceback, and exits 1.
    """


LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

_log = logging.getLogger("helipad.runner")


class ZenohNode(Node):
    """A :class:`Node` over one real Zenoh session.

    Use :meth:`open` (a context manager): it closes everything, session last,
    whatever happens in the body.
    """

    def __init__(self, service: str, vehicle: str, session: zenoh.Session) -> None:
        super().__init__(service, vehicle)
        self.session = session
        self._declared: list[Any] = []  # publishers, subscribers, token: undeclared on close
        self._channels: list[Channel[RawSample]] = []
        self._status_thread: threading.Thread | None = None
        self._status_wake = threading.Event()  # set on close: the status thread ends
        self._closed = False

    @classmethod
    @contextlib.contextmanager
    def open(
        cls,
        service: str,
        vehicle: str,
        config: zenoh.Config,
        *,
        status_period_s: float = 0.0,
    ) -> Iterator[ZenohNode]:
        """Open a session, yield the node, close it whatever happens.

        The liveliness token is declared when the logic is ready (:meth:`Node.announce`,
        called by :func:`serve` once the service is built and subscribed).

        Raises
        ------
        zenoh.ZError
            When the session cannot be opened (e.g. no router at ``--connect``).
        """
        session = zenoh.open(config)
        node = cls(service, vehicle, session)
        try:
            if status_period_s > 0:
                node._start_status_log(status_period_s)
            yield node
        finally:
            node.close()

    def close(self) -> None:
        """Stop, undeclare everything, close the session. Idempotent, never raises."""
        if self._closed:
            return
        self._closed = True
        self.stop(self.stop_reason or "closing")
        for channel in self._channels:
            channel.close()
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as exc:  # keep going: the session must be closed regardless
                self.log.debug("undeclare failed: %s", exc)
        self._declared.clear()
        try:
            self.session.close()
        except Exception as exc:
            self.log.warning("closing the Zenoh session failed: %s", exc)
        if self._status_thread is not None:
            self._status_wake.set()
            self._status_thread.join(timeout=1.0)

    # -- transport --------------------------------------------------------------

    def _declare_publisher(self, key: str) -> Callable[[bytes], None]:
        # Event-driven keys (land/takeoff/hover) must not be lost to a full queue: block.
        # Periodic streams (frames, tracks, velocity) drop instead: a newer one follows.
        _, spec = spec_for_key_expr(key)
        congestion = (
            zenoh.CongestionControl.BLOCK if spec.rate_hz == 0 else zenoh.CongestionControl.DROP
        )
        publisher = self.session.declare_publisher(key, congestion_control=congestion)
        self._declared.append(publisher)
        return publisher.put

    def _declare_subscriber(self, key: str, channel: Channel[RawSample]) -> None:
        put_kind = zenoh.SampleKind.PUT

        def on_sample(sample: zenoh.Sample) -> None:
            # Only a copy into the bounded channel here: never block or call Zenoh.
            if sample.kind == put_kind:
                channel.push(
                    RawSample(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
                )

        self._channels.append(channel)
        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _declare_alive_token(self) -> None:
        self._declared.append(self.session.liveliness().declare_token(self.alive_key))

    def _declare_alive_watch(self, watch: AliveWatch) -> None:
        put_kind = zenoh.SampleKind.PUT

        def on_token(sample: zenoh.Sample) -> None:
            watch._set(sample.kind == put_kind)

        # history=True: a token that already exists is reported at once.
        sub = self.session.liveliness().declare_subscriber(watch.key_expr, on_token, history=True)
        self._declared.append(sub)

    # -- status --------------------------------------------------------------------

    def _start_status_log(self, period_s: float) -> None:
        def loop() -> None:
            while True:
                # Its own wait, not the inbox's: the inbox wakes every waiter on every
                # message, which cost this thread a wake-up (and the GIL) per sample.
                deadline = time.monotonic() + period_s
                while self.ok() and (remaining := deadline - time.monotonic()) > 0:
                    self._status_wake.wait(min(remaining, WAIT_SLICE_S))  # early on stop
                if not self.ok():
                    return
                self.log.info("%s", self.status_line())

        self._status_thread = threading.Thread(
            target=loop, name=f"{self.service}-status", daemon=True
        )
        self._status_thread.start()


def setup_logging(level: str) -> None:
    """Log to stderr at ``level`` (stdout stays for results), Zenoh's own log from RUST_LOG."""
    numeric = logging.getLevelName(level.upper())
    if not isinstance(numeric, int):
        raise ValueError(f"log_level: unknown logging level {level!r}")
    # No force=True: a host that already configured logging (pytest, the CLI) keeps its
    # handlers; only the level is ours.
    logging.basicConfig(level=numeric, stream=sys.stderr, format=LOG_FORMAT)
    logging.getLogger().setLevel(numeric)
    with contextlib.suppress(Exception):  # Zenoh's Rust logger may already be set
        zenoh.try_init_log_from_env()


class SignalStop:
    """Turns SIGINT/SIGTERM into a stop request for a node, even one not opened yet.

    The first signal asks the attached node to stop (or remembers the request until
    :meth:`attach`); a second one raises KeyboardInterrupt, for logic stuck in a long
    computation. The handler takes no lock and logs nothing: the main thread may
    hold those locks when the signal lands.
    """

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self._node: Node | None = None

    def attach(self, node: Node) -> None:
        """Direct stop requests to ``node`` (one that already arrived is applied now)."""
        self._node = node
        if self.signal_name is not None:
            node.request_stop(self.signal_name)

    def handler(self, signum: int, frame: FrameType | None) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name
        if self._node is not None:
            self._node.request_stop(self.signal_name)


@contextlib.contextmanager
def stop_on_signals(
    signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[SignalStop]:
    """Install :class:`SignalStop` handlers for ``signals`` while active, then restore.

    Install it before opening the session and leave it until after closing, so a
    signal at any moment ends in a clean close. Off the main thread (where Python
    does not allow signal handlers) it installs nothing.
    """
    stopper = SignalStop()
    if threading.current_thread() is not threading.main_thread():
        yield stopper
        return
    previous = {sig: signal.signal(sig, stopper.handler) for sig in signals}
    try:
        yield stopper
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def build_service_parser(
    service: str,
    settings_cls: type[ServiceSettings],
    description: str | None = None,
    prog: str | None = None,
) -> argparse.ArgumentParser:
    """The argument parser every service has: Zenoh flags plus its settings flags."""
    parser = argparse.ArgumentParser(
        prog=prog or f"python -m services.{service}", description=description
    )
    add_zenoh_args(parser)
    add_settings_args(parser, settings_cls)
    return parser


def run_service(
    service: str,
    logic: Callable[[Node, S], None],
    settings_cls: type[S],
    argv: Sequence[str] | None = None,
    *,
    description: str | None = None,
    prog: str | None = None,
    add_args: Callable[[argparse.ArgumentParser], None] | None = None,
) -> int:
    """Parse flags, open the session, run ``logic(node, settings)``, close. Returns the exit code.

    ``add_args`` adds flags of the service's own to the parser (a short alias of a
    setting's flag, with the setting's name as ``dest``). Exit codes: 0 after a clean
    stop (signal or the logic returning), 1 when the session cannot be opened or the
    logic raised, 2 for bad flags or settings.
    """
    parser = build_service_parser(service, settings_cls, description, prog)
    if add_args is not None:
        add_args(parser)
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(settings_cls, args, service=service)
        config = config_from_args(args)
        setup_logging(settings.log_level)
    except ValueError as exc:
        parser.print_usage(sys.stderr)
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    log = logging.getLogger(f"helipad.{service}")
    with stop_on_signals() as signals:
        try:
            with ZenohNode.open(
                service, settings.vehicle, config, status_period_s=settings.status_period_s
            ) as node:
                signals.attach(node)
                log.info(
                    "%s started on vehicle %s (zid %s)",
                    service,
                    settings.vehicle,
                    node.session.zid(),
                )
                try:
                    logic(node, settings)
                except KeyboardInterrupt:
                    node.request_stop("interrupted")
                log.info(
                    "%s stopping (%s); %s",
                    service,
                    node.stop_reason or "logic returned",
                    node.status_line(),
                )
        except zenoh.ZError as exc:
            log.error("%s: Zenoh session failed: %s", service, exc)
            return EXIT_FAILED
        except ServiceStartError as exc:
            log.error("%s: %s", service, exc)
            return EXIT_FAILED
        except Exception:
            log.exception("%s failed", service)
            return EXIT_FAILED
    return EXIT_OK


# -- the service loop -------------------------------------------------------------------

#: Longest wait of a service without a clock of its own, seconds (a stop is noticed sooner).
IDLE_WAIT_S = 0.5


class Inputs:
    """A service's subscriptions, made from its row of the service table.

    Subscribes, in table order, to every input the service wants (all of them, or the
    names its ``inputs()`` method returns: inputs that a setting turns on) and hands
    pending messages to its ``on_<input>`` methods in that order. The
    :data:`schemas.io.ALL_KEYS` input is a raw subscription (``RawSample``: key, bytes,
    receive time) to the service's ``key_pattern`` attribute (a key expression or a tuple
    of them), or to every key of the node's vehicle.
    """

    def __init__(self, node: Node, service: Any, io: ServiceIO) -> None:
        self.node, self.service, self.io = node, service, io
        wanted_fn = getattr(service, "inputs", None)
        wanted = {i.name for i in io.inputs} if wanted_fn is None else set(wanted_fn())
        unknown = wanted - {i.name for i in io.inputs}
        if unknown:
            raise ValueError(f"{io.name}: inputs {sorted(unknown)} are not in its table row")
        self.entries: list[tuple[Input, _Receiver[Any], Callable[[Any], Any]]] = []
        for row in io.inputs:
            if row.name not in wanted:
                continue
            handler = getattr(service, row.handler, None)
            if not callable(handler):
                raise TypeError(f"{type(service).__name__} has no {row.handler}() for {row.name}")
            self.entries.append((row, self._subscribe(row), handler))

    def _subscribe(self, row: Input) -> _Receiver[Any]:
        if row.name == ALL_KEYS:  # raw samples with their receive time (the recorder's)
            key = getattr(self.service, "key_pattern", None)
            if not isinstance(key, str | tuple):  # a tuple: several key expressions, one queue
                key = vehicle_wildcard(self.node.vehicle)
            return self.node.subscribe_raw(key, depth=row.depth, label="all")
        return self.node.subscribe(row.name, depth=row.depth)

    def handle_pending(self) -> int:
        """Hand every message pending now to its handler, input by input in table order.

        Only what is pending when an input's turn comes is handled: a message arriving
        meanwhile waits for the next round, after the inputs before it. Returns the count.
        """
        handled = 0
        for row, receiver, handler in self.entries:
            for _ in range(receiver.pending):
                msg = receiver.try_recv()
                if msg is None:  # undecodable ones are counted and skipped
                    break
                handled += 1
                self._call(row, handler, msg)
        return handled

    def _call(self, row: Input, handler: Callable[[Any], Any], msg: Any) -> None:
        try:
            handler(msg)
        except ValueError as exc:  # bad content in a valid message: this one is ignored
            self.node.log.warning("%s %s ignored: %s", row.name, getattr(msg, "seq", ""), exc)
        except Exception:  # a library bug costs this message, never the service
            self.node.library_error(f"{row.handler} on {row.name} {getattr(msg, 'seq', '')}")

    def close(self) -> None:
        """Stop receiving; what is pending stays and can still be handled."""
        for _, receiver, _ in self.entries:
            receiver.close()


def serve(node: Node, service: Any, io: ServiceIO) -> None:
    """Run a service object over ``node`` until the node stops.

    ``service`` was built as ``Cls(node, settings)`` (its publishers declared). This
    subscribes per ``io``, calls ``start()`` if the service has one (a backend to
    open), declares the liveliness token (from now on what peers publish is heard),
    then loops: hand pending messages to the ``on_<input>`` methods in table order,
    call ``tick(now_s)`` if the service has one (it returns the seconds until it wants
    the next call), wait for input. At the end an input that must not drop
    (:data:`schemas.io.UNBOUNDED`) is closed and handled to its last message, and
    ``close()`` is called if the service has one (also when the loop fails).
    """
    inputs = Inputs(node, service, io)
    start: Callable[[], None] | None = getattr(service, "start", None)
    if start is not None:
        start()
    node.announce()
    tick: Callable[[float], float] | None = getattr(service, "tick", None)
    try:
        while node.ok():
            inputs.handle_pending()
            wait_s = IDLE_WAIT_S if tick is None else min(IDLE_WAIT_S, max(0.0, tick(node.now_s())))
            node.wait(wait_s)
        if any(row.depth == UNBOUNDED for row, _, _ in inputs.entries):
            inputs.close()
            inputs.handle_pending()
    finally:
        close = getattr(service, "close", None)
        if callable(close):
            close()
