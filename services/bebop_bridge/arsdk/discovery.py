"""The ARSDK3 discovery handshake (libARDiscovery "connection" over TCP).

The controller opens TCP to the drone's discovery port (``DEFAULT_DISCOVERY_PORT`` on a
real Bebop 2, at ``BEBOP_DEFAULT_IP`` on its own Wi-Fi) and sends one JSON object, NUL
terminated::

    {"controller_type": "...", "controller_name": "...", "d2c_port": 43210,
     "arstream2_client_stream_port": 55004, "arstream2_client_control_port": 55005}

The drone answers one JSON object (NUL terminated) and closes::

    {"status": 0, "c2d_port": 54321, "arstream2_server_stream_port": 5004,
     "arstream2_server_control_port": 5005, ...}

``status`` 0 means accepted; ``c2d_port`` is where the controller sends its
ARNetworkAL frames; the drone sends its own to the controller's ``d2c_port``
and its RTP video to ``arstream2_client_stream_port``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

#: A real Bebop 2's address on its own Wi-Fi, and its discovery (handshake) TCP port.
BEBOP_DEFAULT_IP = "192.168.42.1"
DEFAULT_DISCOVERY_PORT = 44444
MAX_MESSAGE_BYTES = 4096


class DiscoveryError(ConnectionError):
    """The handshake failed: refused, timed out, malformed or a non-zero status."""


@dataclass(frozen=True)
class DiscoveryReply:
    """The drone's answer.

    Attributes
    ----------
    c2d_port : int
        UDP port on the drone for controller -> drone frames.
    stream_port, control_port : int or None
        The drone's ARStream2 RTP/RTCP ports, when it gives them.
    raw : dict
        The whole JSON answer.
    """

    c2d_port: int
    stream_port: int | None = None
    control_port: int | None = None
    raw: dict[str, Any] = field(default_factory=dict)


def _read_json(sock: socket.socket) -> dict[str, Any]:
    """Read one NUL-terminated (or connection-closed) JSON object."""
    buf = bytearray()
    while len(buf) <= MAX_MESSAGE_BYTES:
        chunk = sock.recv(1024)
        if not chunk:
            break
        buf += chunk
        if b"\0" in chunk:
            break
        with contextlib.suppress(ValueError):
            value = json.loads(buf.decode("utf-8"))
            if isinstance(value, dict):
                return value
    text = bytes(buf).split(b"\0", 1)[0].decode("utf-8", errors="replace").strip()
    if not text:
        raise DiscoveryError("the peer sent no JSON")
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise DiscoveryError(f"the peer sent malformed JSON: {text[:80]!r}") from exc
    if not isinstance(value, dict):
        raise DiscoveryError(f"the peer sent JSON that is not an object: {text[:80]!r}")
    return value


def _port(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 < value < 65536:
        raise DiscoveryError(f"{name} must be a port number, got {value!r}")
    return value


def discover(
    host: str,
    port: int = DEFAULT_DISCOVERY_PORT,
    *,
    d2c_port: int,
    controller_name: str = "helipad",
    controller_type: str = "helipad-bridge",
    stream_port: int | None = None,
    control_port: int | None = None,
    timeout_s: float = 3.0,
) -> DiscoveryReply:
    """Run the controller side of the handshake.

    Raises
    ------
    DiscoveryError
        On refusal, timeout, malformed JSON or ``status != 0``.
    """
    request: dict[str, Any] = {
        "controller_type": controller_type,
        "controller_name": controller_name,
        "d2c_port": _port(d2c_port, "d2c_port"),
    }
    if stream_port is not None:
        request["arstream2_client_stream_port"] = _port(stream_port, "stream_port")
    if control_port is not None:
        request["arstream2_client_control_port"] = _port(control_port, "control_port")
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            sock.settimeout(timeout_s)
            sock.sendall(json.dumps(request).encode("utf-8") + b"\0")
            reply = _read_json(sock)
    except OSError as exc:
        if isinstance(exc, DiscoveryError):
            raise
        raise DiscoveryError(f"discovery with {host}:{port} failed: {exc}") from exc
    status = reply.get("status")
    if status != 0:
        raise DiscoveryError(f"the drone refused the connection (status {status!r})")
    stream = reply.get("arstream2_server_stream_port")
    control = reply.get("arstream2_server_control_port")
    return DiscoveryReply(
        c2d_port=_port(reply.get("c2d_port"), "c2d_port"),
        stream_port=stream if isinstance(stream, int) else None,
        control_port=control if isinstance(control, int) else None,
        raw=reply,
    )


Handler = Callable[[dict[str, Any], str], dict[str, Any]]


class DiscoveryServer:
    """The drone side: accepts handshakes on ``(host, port)`` (0 picks a free port).

    ``handler(request, peer_host)`` returns the JSON reply; a handler that
    raises answers ``{"status": -1}``. Malformed requests are answered with
    ``{"status": -1}`` and counted in ``rejected``.
    """

    def __init__(self, host: str, port: int, handler: Handler) -> None:
        self._handler = handler
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.listen(4)
        self._sock.settimeout(0.2)
        self.port: int = self._sock.getsockname()[1]
        self.accepted = 0
        self.rejected = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="discovery-server", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, peer = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            with conn:
                self._serve(conn, peer[0])

    def _serve(self, conn: socket.socket, peer_host: str) -> None:
        conn.settimeout(2.0)
        try:
            request = _read_json(conn)
            reply = self._handler(request, peer_host)
            self.accepted += int(reply.get("status") == 0)
        except (DiscoveryError, OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("discovery request rejected: %s", exc)
            self.rejected += 1
            reply = {"status": -1}
        with contextlib.suppress(OSError):
            conn.sendall(json.dumps(reply).encode("utf-8") + b"\0")

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        self._thread.join(timeout=2.0)
