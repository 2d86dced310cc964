"""Building a ``zenoh.Config`` from the standard Zenoh flags.

Every process of the system (services, router, benchmarks) takes the flags the
zenoh-python examples take: ``--mode``, ``--connect``, ``--listen``,
``--config FILE`` and ``--no-multicast-scouting`` (plus ``--cert/--key/--ca`` for
mutual TLS on ``tls/`` endpoints), and honours the environment
variable ``ZENOH_CONFIG`` (a config file path, as ``zenohd`` does).

Precedence, later wins: the file named by ``ZENOH_CONFIG``, replaced by the
file given with ``--config``, then each explicit flag inserted on top. Two files
are not merged: the one on the command line is the one the user meant.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import zenoh

MODES = ("peer", "client", "router")

#: Environment variable naming a Zenoh config file (the name zenohd uses too).
ZENOH_CONFIG_ENV = "ZENOH_CONFIG"

# Protocols whose address is host:port; an endpoint on one of these without a valid
# port is the most common typo ("tcp/127.0.0.1"), and Zenoh only notices it at open.
#: Batches (64 KiB each) of the ``data`` priority's transmit queue when no config file
#: is given. Zenoh's default, 2, holds a third of one 856x480 mono8 frame (411 KB); a
#: frame published while the link is briefly slow (a router busy with connecting
#: clients, a loaded 2-core machine) waits at most 50 ms for room for its fragments and
#: is then dropped whole. 16 (Zenoh's maximum) holds two frames; frames are still
#: dropped, as ``CongestionControl.DROP`` means, when the link stays congested.
#: Our config files under ``config/`` set the same value.
TX_DATA_QUEUE_BATCHES = 16

_HOST_PORT_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<address>[^?#]+)(?P<rest>[?#].*)?$")


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """Add the standard Zenoh flags to ``parser`` (in their own argument group)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--mode",
        choices=MODES,
        default=None,
        help="Zenoh session mode (default: from config, else peer)",
    )
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    group.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help=f"Zenoh config file (json5); replaces ${ZENOH_CONFIG_ENV}",
    )
    group.add_argument(
        "--no-multicast-scouting",
        action="store_true",
        help="disable multicast scouting (use explicit --connect endpoints)",
    )
    group.add_argument(
        "--cert",
        default=None,
        metavar="PEM",
        help="TLS: this node's certificate (helipad certs issue); with --key, --ca",
    )
    group.add_argument("--key", default=None, metavar="PEM", help="TLS: its private key")
    group.add_argument(
        "--ca",
        default=None,
        metavar="PEM",
        help="TLS: the CA certificate the peer's certificate must be signed by",
    )


def validate_endpoint(endpoint: str, *, flag: str = "endpoint") -> str:
    """Check one Zenoh endpoint string and return it unchanged.

    Parameters
    ----------
    endpoint : str
        ``<protocol>/<address>[?<metadata>][#<config>]``, e.g. ``tcp/127.0.0.1:7447``.
    flag : str
        Name of the flag the value came from, for the error message.

    Raises
    ------
    ValueError
        Naming ``flag`` and the endpoint, when it is not of that form or, for the IP
        protocols (tcp, udp, tls, quic, ws), when the address is not ``host:port``
        with a port in 0..65535.
    """
    if not isinstance(endpoint, str):
        raise ValueError(f"{flag}: endpoint must be a string, got {type(endpoint).__name__}")
    match = _ENDPOINT_RE.match(endpoint.strip())
    if match is None:
        raise ValueError(
            f"{flag}: malformed endpoint {endpoint!r}, expected <protocol>/<address>, "
            "e.g. tcp/127.0.0.1:7447"
        )
    if match["proto"] in _HOST_PORT_PROTOCOLS:
        host, sep, port = match["address"].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(
                f"{flag}: malformed endpoint {endpoint!r}, a {match['proto']} address is "
                "host:port with a port in 0..65535, e.g. tcp/127.0.0.1:7447"
            )
    return endpoint.strip()


def load_config_file(path: str | os.PathLike[str], *, source: str = "--config") -> zenoh.Config:
    """Read a Zenoh config file (json5, json or yaml, by extension).

    Raises
    ------
    ValueError
        Naming ``source`` and the path, when the file is missing or Zenoh cannot
        parse it.
    """
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"{source}: Zenoh config file {str(file)!r} does not exist")
    try:
        return zenoh.Config.from_file(str(file))
    except zenoh.ZError as exc:
        raise ValueError(f"{source}: cannot parse Zenoh config file {str(file)!r}: {exc}") from exc


@dataclass(frozen=True)
class TlsFiles:
    """A node's certificate, its key and the CA it trusts (PEM paths; mutual TLS)."""

    cert: str
    key: str
    ca: str

    @classmethod
    def from_flags(cls, cert: str | None, key: str | None, ca: str | None) -> TlsFiles | None:
        """``--cert/--key/--ca``: all three or none.

        Raises
        ------
        ValueError
            Naming the flag, when only some are given or a file is missing.
        """
        given = {"--cert": cert, "--key": key, "--ca": ca}
        if not any(given.values()):
            return None
        for flag, value in given.items():
            if not value:
                raise ValueError(f"{flag}: missing (TLS needs --cert, --key and --ca together)")
            if not Path(value).is_file():
                raise ValueError(f"{flag}: no file {value!r}")
        assert cert and key and ca
        return cls(str(Path(cert).resolve()), str(Path(key).resolve()), str(Path(ca).resolve()))

    def argv(self) -> list[str]:
        """The flags that give a child process these files."""
        return ["--cert", self.cert, "--key", self.key, "--ca", self.ca]


def tls_settings(tls: TlsFiles) -> dict[str, object]:
    """Zenoh's ``transport/link/tls`` block: the same certificate to listen and to connect."""
    return {
        "root_ca_certificate": tls.ca,
        "listen_certificate": tls.cert,
        "listen_private_key": tls.key,
        "connect_certificate": tls.cert,
        "connect_private_key": tls.key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def build_config(
    *,
    mode: str | None = None,
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    config_file: str | os.PathLike[str] | None = None,
    multicast_scouting: bool | None = None,
    env: Mapping[str, str] | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """Build a ``zenoh.Config``: base file, then explicit settings on top.

    Parameters
    ----------
    mode : {"peer", "client", "router"} or None
        Session mode; None keeps the file's (or Zenoh's default, peer).
    connect, listen : iterable of str
        Endpoints; when non-empty they replace the file's lists.
    config_file : path or None
        Config file; when None, ``env["ZENOH_CONFIG"]`` is used if set.
    multicast_scouting : bool or None
        Force multicast scouting on or off; None keeps the file's setting.
    env : mapping or None
        Environment to read ``ZENOH_CONFIG`` from (default ``os.environ``).
    tls : TlsFiles or None
        Certificate, key and CA for ``tls/`` endpoints (mutual TLS); they replace the
        file's.

    Raises
    ------
    ValueError
        For a bad mode, a malformed endpoint, or a missing/unparseable file.
    """
    environ = os.environ if env is None else env
    if config_file is not None:
        config = load_config_file(config_file, source="--config")
    elif environ.get(ZENOH_CONFIG_ENV):
        config = load_config_file(environ[ZENOH_CONFIG_ENV], source=ZENOH_CONFIG_ENV)
    else:
        config = zenoh.Config()
        _insert(config, "transport/link/tx/queue/size/data", TX_DATA_QUEUE_BATCHES, "default")
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
        _insert(config, "mode", mode, "--mode")
    connect_list = [validate_endpoint(e, flag="--connect") for e in connect]
    listen_list = [validate_endpoint(e, flag="--listen") for e in listen]
    if connect_list:
        _insert(config, "connect/endpoints", connect_list, "--connect")
    if listen_list:
        _insert(config, "listen/endpoints", listen_list, "--listen")
    if multicast_scouting is not None:
        _insert(config, "scouting/multicast/enabled", multicast_scouting, "--no-multicast-scouting")
    if tls is not None:
        _insert(config, "transport/link/tls", tls_settings(tls), "--cert/--key/--ca")
    return config


def config_from_args(
    args: argparse.Namespace, env: Mapping[str, str] | None = None
) -> zenoh.Config:
    """The ``zenoh.Config`` described by flags added with :func:`add_zenoh_args`.

    Raises
    ------
    ValueError
        For a malformed endpoint or a missing/unparseable config file (the message
        names the flag or ``ZENOH_CONFIG``).
    """
    return build_config(
        mode=args.mode,
        connect=args.connect,
        listen=args.listen,
        config_file=args.config,
        multicast_scouting=False if args.no_multicast_scouting else None,
        env=env,
        tls=TlsFiles.from_flags(
            getattr(args, "cert", None), getattr(args, "key", None), getattr(args, "ca", None)
        ),
    )


def zenoh_argv(
    *,
    mode: str | None = None,
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    config_file: str | None = None,
    no_multicast_scouting: bool = False,
) -> list[str]:
    """The command-line flags that reproduce these settings (for launching a child process)."""
    argv: list[str] = []
    if mode is not None:
        argv += ["--mode", mode]
    for endpoint in connect:
        argv += ["--connect", endpoint]
    for endpoint in listen:
        argv += ["--listen", endpoint]
    if config_file is not None:
        argv += ["--config", config_file]
    if no_multicast_scouting:
        argv.append("--no-multicast-scouting")
    return argv


def _insert(config: zenoh.Config, key: str, value: object, source: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ValueError(f"{source}: Zenoh rejected {key}={value!r}: {exc}") from exc
