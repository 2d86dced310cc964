"""``RtspServer``: the fake autopilot's camera served as RTSP 1.0 at ``rtsp://HOST:PORT/camera``.

A minimal server of the methods the client asks (OPTIONS, DESCRIBE, SETUP, PLAY,
GET_PARAMETER, TEARDOWN), on the same wire format (``services.bebop_bridge.rtsp``). One
track, H.264 in RTP payload type 96, control ``trackID=0``; RTP over UDP to the client's
``client_port`` or interleaved in its RTSP connection. ``broadcast`` hands every playing
session the packets of the one encoder (``stream_video``); a session neither refreshed by
a request nor torn down within ``session_timeout_s`` is dropped, as RFC 2326 says.
Answers: 404 for another path, 454 for an unknown session, 455 for PLAY before SETUP,
461 for a transport it does not serve, 501 for other methods, 400 (then the connection is
closed) for bytes that are not a request.
"""

from __future__ import annotations

import contextlib
import logging
import secrets
import socket
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass, field

from services.bebop_bridge.rtspwire import (
    Interleaved,
    RtspError,
    RtspRequest,
    Transport,
    build_sdp,
    format_response,
    parse_transport,
    take_message,
    udp_port_pair,
)
from services.bebop_bridge.video import H264_PAYLOAD_TYPE

log = logging.getLogger(__name__)

PUBLIC = "OPTIONS, DESCRIBE, SETUP, PLAY, GET_PARAMETER, TEARDOWN"
TRACK = "trackID=0"


@dataclass
class _Session:
    sid: str
    conn: socket.socket
    transport: Transport
    peer: str
    playing: bool = False
    seen_s: float = field(default_factory=time.monotonic)


class RtspServer:
    """Serve one H.264 stream over RTSP on ``host:port`` (0 picks one; read ``.port``).

    ``parameter_sets`` (SPS, PPS) go into the SDP's ``sprop-parameter-sets``.
    """

    def __init__(
        self,
        port: int = 0,
        *,
        host: str = "127.0.0.1",
        path: str = "/camera",
        parameter_sets: tuple[bytes, ...] = (),
        session_timeout_s: int = 60,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.host, self.path = host, path
        self.parameter_sets = parameter_sets
        self.session_timeout_s = session_timeout_s
        self._clock = clock
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(8)
        self._listen.settimeout(0.2)
        self.port: int = self._listen.getsockname()[1]
        self._rtp, self._rtcp = udp_port_pair(host)  # RTCP from clients is not read
        self._lock = threading.Lock()
        self._sessions: dict[str, _Session] = {}
        self._conns: dict[socket.socket, threading.Lock] = {}
        self._stop = threading.Event()
        self.counters: dict[str, int] = {
            "connections": 0,
            "requests": 0,
            "bad_requests": 0,
            "sessions": 0,
            "expired": 0,
            "teardowns": 0,
            "packets": 0,
        }
        self._threads = [
            threading.Thread(target=self._accept_loop, name="rtsp-accept", daemon=True)
        ]
        self._threads[0].start()

    @property
    def url(self) -> str:
        return f"rtsp://{self.host}:{self.port}{self.path}"

    @property
    def playing(self) -> bool:
        """True while a session plays (the stream is worth encoding)."""
        with self._lock:
            return any(s.playing for s in self._sessions.values())

    def broadcast(self, packet: bytes) -> None:
        """One RTP packet to every playing session; a session that cannot take it is dropped."""
        now = self._clock()
        with self._lock:
            sessions = list(self._sessions.values())
            for s in sessions:
                if now - s.seen_s > self.session_timeout_s:
                    self._sessions.pop(s.sid, None)
                    self.counters["expired"] += 1
                    log.info("rtsp server: session %s timed out", s.sid)
        for s in sessions:
            if not s.playing:
                continue
            t = s.transport
            try:
                if t.tcp:
                    channel = t.interleaved[0] if t.interleaved else 0
                    frame = b"$" + bytes([channel]) + len(packet).to_bytes(2, "big") + packet
                    self._send(s.conn, frame)
                elif t.client_port is not None:
                    self._rtp.sendto(packet, (s.peer, t.client_port[0]))
            except OSError as exc:
                log.info("rtsp server: session %s dropped: %s", s.sid, exc)
                with self._lock:
                    self._sessions.pop(s.sid, None)
                continue
            self.counters["packets"] += 1

    def close(self) -> None:
        """Stop serving: every connection is closed (the clients see the stream end)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listen.close()
        with self._lock:
            conns = list(self._conns)
            self._sessions.clear()
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            c.close()
        for t in self._threads:
            t.join(timeout=2.0)
        self._rtp.close()
        self._rtcp.close()

    def __enter__(self) -> RtspServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- connections --------------------------------------------------------------------

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self._listen.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(1.0)
            with self._lock:
                self._conns[conn] = threading.Lock()
                self.counters["connections"] += 1
            t = threading.Thread(
                target=self._serve, args=(conn, addr[0]), name="rtsp-conn", daemon=True
            )
            self._threads.append(t)
            t.start()

    def _send(self, conn: socket.socket, data: bytes) -> None:
        with self._lock:
            lock = self._conns.get(conn)
        if lock is None:
            raise OSError("connection closed")
        with lock:
            conn.sendall(data)

    def _serve(self, conn: socket.socket, peer: str) -> None:
        buf = bytearray()
        try:
            while not self._stop.is_set():
                try:
                    item = take_message(buf)
                except RtspError as exc:
                    self.counters["bad_requests"] += 1
                    log.info("rtsp server: bad request from %s: %s", peer, exc)
                    self._send(conn, format_response(400, "Bad Request", None))
                    return
                if item is None:
                    try:
                        data = conn.recv(65536)
                    except TimeoutError:
                        continue
                    if not data:
                        return
                    buf += data
                elif isinstance(item, RtspRequest):
                    self.counters["requests"] += 1
                    self._send(conn, self._answer(item, conn, peer))
                elif isinstance(item, Interleaved):
                    continue  # the client's RTCP: not needed here
                else:
                    return  # a response: not a client
        except OSError:
            return
        finally:
            with self._lock:
                self._conns.pop(conn, None)
                for sid in [k for k, s in self._sessions.items() if s.conn is conn]:
                    # RTSP sessions outlive connections, but this server's UDP peers are
                    # one connection each: a client gone is a session gone.
                    del self._sessions[sid]
            conn.close()

    # -- requests -----------------------------------------------------------------------

    def _answer(self, req: RtspRequest, conn: socket.socket, peer: str) -> bytes:
        cseq = req.cseq
        if cseq is None:
            return format_response(400, "Bad Request (no CSeq)", None)
        method = req.method.upper()
        path = urllib.parse.urlsplit(req.uri).path if req.uri != "*" else "*"
        if method == "OPTIONS":
            self._refresh(req)
            return format_response(200, "OK", cseq, {"Public": PUBLIC})
        if method not in ("DESCRIBE", "SETUP", "PLAY", "GET_PARAMETER", "TEARDOWN"):
            return format_response(501, "Not Implemented", cseq, {"Public": PUBLIC})
        base = path.rstrip("/")
        if base not in (self.path, f"{self.path}/{TRACK}"):
            return format_response(404, "Not Found", cseq)
        if method == "DESCRIBE":
            sdp = build_sdp(self.host, self.parameter_sets, payload_type=H264_PAYLOAD_TYPE)
            headers = {"Content-Type": "application/sdp", "Content-Base": f"{self.url}/"}
            return format_response(200, "OK", cseq, headers, sdp.encode())
        if method == "SETUP":
            return self._setup(req, cseq, conn, peer)
        session = self._refresh(req)
        if session is None:
            return format_response(454, "Session Not Found", cseq)
        if method == "PLAY":
            session.playing = True
            log.info("rtsp server: session %s plays to %s", session.sid, peer)
            return format_response(200, "OK", cseq, {"Session": session.sid, "Range": "npt=0.000-"})
        if method == "TEARDOWN":
            with self._lock:
                self._sessions.pop(session.sid, None)
                self.counters["teardowns"] += 1
            return format_response(200, "OK", cseq, {"Session": session.sid})
        return format_response(200, "OK", cseq, {"Session": session.sid})

    def _refresh(self, req: RtspRequest) -> _Session | None:
        sid = req.headers.get("session", "").partition(";")[0].strip()
        with self._lock:
            s = self._sessions.get(sid)
            if s is not None:
                s.seen_s = self._clock()
            return s

    def _setup(self, req: RtspRequest, cseq: int, conn: socket.socket, peer: str) -> bytes:
        if not urllib.parse.urlsplit(req.uri).path.rstrip("/").endswith(TRACK):
            return format_response(404, "Not Found (SETUP names the track)", cseq)
        if "session" in req.headers and self._refresh(req) is None:
            return format_response(454, "Session Not Found", cseq)
        try:
            asked = parse_transport(req.headers.get("transport", ""))
        except ValueError as exc:
            log.info("rtsp server: SETUP from %s: %s", peer, exc)
            return format_response(461, "Unsupported Transport", cseq)
        if not asked.unicast or (asked.tcp and asked.interleaved is None):
            return format_response(461, "Unsupported Transport", cseq)
        if not asked.tcp and asked.client_port is None:
            return format_response(461, "Unsupported Transport", cseq)
        if asked.tcp:
            chosen = Transport(tcp=True, interleaved=asked.interleaved)
        else:
            rtp_port = self._rtp.getsockname()[1]
            chosen = Transport(
                tcp=False, client_port=asked.client_port, server_port=(rtp_port, rtp_port + 1)
            )
        session = _Session(secrets.token_hex(8), conn, chosen, peer, seen_s=self._clock())
        with self._lock:
            self._sessions[session.sid] = session
            self.counters["sessions"] += 1
        return format_response(
            200,
            "OK",
            cseq,
            {
                "Transport": chosen.header(),
                "Session": f"{session.sid};timeout={self.session_timeout_s}",
            },
        )
