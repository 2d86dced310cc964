"""``helipad router`` / ``python -m services.router``: a Zenoh router in a Python session.

zenohd is not needed: a zenoh-python session opened in ``router`` mode routes
between its clients and peers, and applies the config's downsampling and access
control rules (see ``config/router.json5``). With no ``--listen`` and no config
file it listens on ``tcp/0.0.0.0:7447``. It logs each node that connects or
leaves, and exits cleanly (session closed) on SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType

import zenoh

from services.common.runner import EXIT_FAILED, EXIT_OK, EXIT_USAGE, LOG_FORMAT
from services.common.zenoh_config import (
    ZENOH_CONFIG_ENV,
    TlsFiles,
    add_zenoh_args,
    build_config,
)

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"

log = logging.getLogger("helipad.router")


#: Zenoh's own log when RUST_LOG is not set: its warnings (a TLS handshake refused,
#: a link lost) and, with ``--log-refusals``, each access-control decision (logged once
#: per face and key, as Zenoh caches it: "... CertCommonName(viewer) ... is unauthorized
#: to Put (ingress) on helipad/bebop1/cmd/emergency").
RUST_LOG_DEFAULT = "warn"
RUST_LOG_REFUSALS = "warn,zenoh::net::routing::interceptor::access_control=trace"


def add_router_args(parser: argparse.ArgumentParser) -> None:
    """The router's flags: the standard Zenoh ones (``--mode`` is forced to router)."""
    add_zenoh_args(parser)
    parser.add_argument(
        "--log-refusals",
        action="store_true",
        help="log every access-control decision (Zenoh trace, on stderr)",
    )
    parser.add_argument(
        "--insecure-link",
        choices=["air", "ground"],
        default=None,
        help="INSECURE: the link is plain TCP; replace the config's access "
        "control (air: the ground router named by its Zenoh id; "
        "ground: none)",
    )


def router_config(args: argparse.Namespace, env: dict[str, str] | None = None) -> zenoh.Config:
    """The router's ``zenoh.Config``: mode router, default listen endpoint when none is given.

    Raises
    ------
    ValueError
        For a malformed endpoint, a missing/unparseable config file, or a mode other
        than router.
    """
    if args.mode not in (None, "router"):
        raise ValueError(f"--mode: the router runs in router mode, got {args.mode!r}")
    import os

    environ = os.environ if env is None else env
    has_file = args.config is not None or bool(environ.get(ZENOH_CONFIG_ENV))
    listen = list(args.listen) or ([] if has_file else [DEFAULT_LISTEN])
    config = build_config(
        mode="router",
        connect=args.connect,
        listen=listen,
        config_file=args.config,
        multicast_scouting=False if args.no_multicast_scouting else None,
        env=environ,
        tls=TlsFiles.from_flags(args.cert, args.key, args.ca),
    )
    if getattr(args, "insecure_link", None) is not None:
        from services.router.acl import air_acl_insecure

        acl = air_acl_insecure() if args.insecure_link == "air" else {"enabled": False}
        config.insert_json5("access_control", json.dumps(acl))
    return config


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM. Returns the exit code."""
    try:
        config = router_config(args)
    except ValueError as exc:
        print(f"helipad router: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.insecure_link is not None:
        log.warning(
            "INSECURE link (%s side): plain TCP, no authentication, rules by a Zenoh "
            "id anyone can claim",
            args.insecure_link,
        )
    with contextlib.suppress(Exception):  # Zenoh's Rust logger may already be set
        zenoh.init_log_from_env_or(RUST_LOG_REFUSALS if args.log_refusals else RUST_LOG_DEFAULT)
    stop = threading.Event()
    # Handlers first: a SIGTERM that lands while the session opens still closes it.
    with _stop_on_signals(stop):
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            log.error("cannot start the router: %s", exc)
            return EXIT_FAILED
        try:
            # history=True: clients that connected while the session was opening are reported too.
            listener = session.info.declare_transport_events_listener(
                _log_transport_event, history=True
            )
            try:
                log.info(
                    "router %s listening on %s", session.zid(), config.get_json("listen/endpoints")
                )
                while not stop.wait(0.2):
                    pass
                log.info("router stopping")
            finally:
                listener.undeclare()
        finally:
            session.close()
    return EXIT_OK


def _log_transport_event(event: zenoh.TransportEvent) -> None:
    # Runs on a Zenoh callback thread: log only.
    verb = "connected" if event.kind == zenoh.SampleKind.PUT else "disconnected"
    log.info("%s %s %s", event.transport.whatami, event.transport.zid, verb)


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    # The main thread only waits on `stop` with a timeout, so setting it here is safe.
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    sigs = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, handler) for sig in sigs}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m services.router", description=__doc__)
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    add_router_args(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.router``."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr, format=LOG_FORMAT)
    return run(args)
