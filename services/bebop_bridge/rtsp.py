"""RTSP 1.0 (RFC 2326) client for an H.264 camera: the ``mavlink`` backend's ``rtsp://``.

``RtspCamera`` asks for the stream with OPTIONS, DESCRIBE (the SDP names the H.264 track's
control URL, payload type and ``sprop-parameter-sets``), SETUP (RTP over UDP on an
even/odd ``client_port`` pair, or interleaved in the RTSP connection with
``?transport=tcp``), PLAY; it keeps the session alive (GET_PARAMETER, or OPTIONS when the
server offers no GET_PARAMETER) at half the session timeout and sends TEARDOWN on
``close``. Basic and Digest (RFC 2617) credentials come from ``user:pass@`` in the URL.
The RTP packets go to a ``VideoReceiver`` with no socket of its own (``feed``): the one
depacketiser and decoder of every H.264 source. The wire format is ``rtspwire``'s.

Every read has a deadline. A refused answer, an SDP without H.264 or garbage at set-up is
an ``RtspError`` with a one-line message; once streaming, a closed connection, a refused
keep-alive or ``stall_s`` without RTP is a counted loss and the client sets the session
up again (every ``retry_s``) until closed.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from services.bebop_bridge.rtspwire import (
    H264Track,
    Interleaved,
    RtspError,
    RtspResponse,
    Transport,
    authorization,
    format_request,
    format_response,
    parse_rtsp_url,
    parse_sdp,
    parse_session,
    parse_transport,
    pick_challenge,
    redact,
    skip_garbage,
    take_message,
    udp_port_pair,
)
from services.bebop_bridge.video import START_CODE, VideoFrame, VideoReceiver

__all__ = ["RtspCamera", "RtspError"]

log = logging.getLogger(__name__)


class _LostError(Exception):
    """The stream is gone (the reason is the message); the session is set up again.

    ``closed``: the server closed the connection (no TEARDOWN can be sent on it).
    """

    def __init__(self, why: str, *, closed: bool = False) -> None:
        super().__init__(why)
        self.closed = closed


@dataclass
class _Session:
    """One set-up stream: its RTSP connection and, over UDP, its RTP and RTCP sockets."""

    sock: socket.socket
    buf: bytearray
    sid: str
    timeout_s: int
    keepalive: str
    track: H264Track
    server_host: str
    rtp: socket.socket | None = None
    rtcp: socket.socket | None = None
    channel: int = 0
    last_rtp_s: float = 0.0
    keepalive_due_s: float = 0.0
    keepalive_cseq: int | None = None
    keepalive_sent_s: float = 0.0

    def sockets(self) -> list[socket.socket]:
        return [s for s in (self.sock, self.rtp, self.rtcp) if s is not None]


class RtspCamera:
    """An RTSP H.264 camera decoded into frames (see the module docstring).

    Parameters
    ----------
    url : str
        ``rtsp://[user:pass@]HOST[:PORT]/PATH[?transport=tcp]``.
    clock_ns, on_frame, color
        As ``VideoReceiver``'s: frames are stamped and delivered exactly as an RTP
        camera's are.
    timeout_s : float
        Deadline of each request's answer (and of the TCP connect).
    stall_s : float
        A playing stream with no RTP this long is lost (a hung camera).
    retry_s : float
        Wait between two attempts to set a lost stream up again.
    """

    def __init__(
        self,
        url: str,
        *,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        on_frame: Callable[[VideoFrame], None] | None = None,
        color: bool = False,
        timeout_s: float = 5.0,
        stall_s: float = 5.0,
        retry_s: float = 1.0,
    ) -> None:
        self.url = parse_rtsp_url(url)
        self.name = redact(url)
        self.timeout_s, self.stall_s, self.retry_s = timeout_s, stall_s, retry_s
        self.receiver = VideoReceiver(None, clock_ns=clock_ns, on_frame=on_frame, color=color)
        self.counters: dict[str, int] = {
            "sessions": 0,
            "losses": 0,
            "keepalives": 0,
            "rtp": 0,
            "rtcp": 0,
            "foreign": 0,
            "wrong_payload": 0,
            "bad_bytes": 0,
        }
        #: Why the stream was last lost or refused ("" while it never was).
        self.error = ""
        self._cseq = 0
        self._challenge = ""
        self._nc = 0
        self._session: _Session | None = None
        self._retry_at_s = 0.0
        self._lost_since_s: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Set the stream up (blocking, each answer within ``timeout_s``), then receive.

        Raises
        ------
        RtspError
            If the server cannot be reached or refuses, or offers no H.264 track.
        """
        self._session = self._open()
        self._thread = threading.Thread(target=self._run, name="rtsp-rx", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop receiving, TEARDOWN the session (best effort, short deadline); idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        session, self._session = self._session, None
        if session is not None:
            self._end(session, teardown=True)
        self.receiver.close()

    # -- set-up -------------------------------------------------------------------------

    def _open(self) -> _Session:
        u = self.url
        try:
            sock = socket.create_connection((u.host, u.port), timeout=self.timeout_s)
        except OSError as exc:
            raise RtspError(f"rtsp: cannot connect to {u.host}:{u.port}: {exc}") from None
        sock.settimeout(self.timeout_s)
        buf = bytearray()
        rtp = rtcp = None
        try:
            options = self._request(sock, buf, "OPTIONS", u.request_url)
            public = options.headers.get("public", "").upper()
            described = self._request(
                sock, buf, "DESCRIBE", u.request_url, Accept="application/sdp"
            )
            ctype = described.headers.get("content-type", "application/sdp").lower()
            if not ctype.startswith("application/sdp"):
                raise RtspError(f"rtsp: DESCRIBE answered {ctype!r}, not an SDP")
            base = (
                described.headers.get("content-base")
                or described.headers.get("content-location")
                or u.request_url
            )
            track = parse_sdp(described.body.decode("utf-8", "replace"), base)
            if u.tcp:
                want = Transport(tcp=True, interleaved=(0, 1))
            else:
                rtp, rtcp = udp_port_pair(sock.getsockname()[0])
                port = rtp.getsockname()[1]
                want = Transport(tcp=False, client_port=(port, port + 1))
            setup = self._request(sock, buf, "SETUP", track.control_url, Transport=want.header())
            try:
                sid, timeout_s = parse_session(setup.headers.get("session", ""))
                got = parse_transport(setup.headers.get("transport", ""))
            except ValueError as exc:
                raise RtspError(f"rtsp: SETUP answer: {exc}") from None
            if got.tcp != want.tcp:
                raise RtspError("rtsp: the server chose another transport than the one asked")
            channel = got.interleaved[0] if (got.tcp and got.interleaved) else 0
            self._request(sock, buf, "PLAY", track.session_url, Session=sid, Range="npt=0.000-")
        except (RtspError, OSError) as exc:
            for s in (sock, rtp, rtcp):
                if s is not None:
                    s.close()
            if isinstance(exc, RtspError):
                raise
            raise RtspError(f"rtsp: {u.host}:{u.port}: {exc}") from None
        if track.parameter_sets:  # out-of-band SPS/PPS: the decoder needs them before an IDR
            self.receiver.decoder.decode(b"".join(START_CODE + n for n in track.parameter_sets))
        sock.settimeout(1.0)
        now = time.monotonic()
        self.counters["sessions"] += 1
        log.info(
            "rtsp: %s playing over %s (payload type %d, session timeout %d s)",
            self.name,
            "TCP" if u.tcp else "UDP",
            track.payload_type,
            timeout_s,
        )
        return _Session(
            sock,
            buf,
            sid,
            timeout_s,
            "GET_PARAMETER" if "GET_PARAMETER" in public else "OPTIONS",
            track,
            sock.getpeername()[0],
            rtp,
            rtcp,
            channel,
            last_rtp_s=now,
            keepalive_due_s=now + timeout_s / 2,
        )

    def _headers(self, method: str, uri: str, extra: dict[str, str]) -> dict[str, str]:
        headers = dict(extra)
        if self._challenge:
            self._nc += 1  # Digest's nonce count: one more for each request under the nonce
            headers["Authorization"] = authorization(
                self._challenge, self.url.user, self.url.password, method, uri, nc=self._nc
            )
        return headers

    def _request(
        self, sock: socket.socket, buf: bytearray, method: str, uri: str, **extra: str
    ) -> RtspResponse:
        """Send one request and wait for its answer (one retry with credentials on 401)."""
        for attempt in range(2):
            self._cseq += 1
            cseq = self._cseq
            sock.sendall(format_request(method, uri, cseq, self._headers(method, uri, extra)))
            reply = self._answer(sock, buf, cseq, method)
            if reply.status == 401 and attempt == 0 and self.url.user:
                challenge = pick_challenge(reply.headers.get("www-authenticate", ""))
                if challenge and challenge != self._challenge:
                    self._challenge, self._nc = challenge, 0
                    continue
            if reply.status != 200:
                hint = {
                    401: " (credentials needed or refused: rtsp://USER:PASS@HOST/PATH)",
                    404: " (no such stream: check the path)",
                    454: " (the server forgot the session)",
                    461: " (transport refused: try ?transport=tcp or udp)",
                }.get(reply.status, "")
                raise RtspError(
                    f"rtsp: {method} {redact(uri)}: {reply.status} {reply.reason[:60]}{hint}"
                )
            return reply
        raise AssertionError("unreachable")

    def _answer(self, sock: socket.socket, buf: bytearray, cseq: int, method: str) -> RtspResponse:
        deadline = time.monotonic() + self.timeout_s
        while True:
            item = take_message(buf)
            if isinstance(item, RtspResponse):
                if item.cseq in (cseq, None):  # some cameras leave CSeq out
                    return item
                continue  # a stray answer to an older request
            if item is not None:
                continue  # interleaved data or a request of the server's before we play
            left = deadline - time.monotonic()
            if left <= 0:
                raise RtspError(f"rtsp: no answer to {method} within {self.timeout_s:g} s")
            sock.settimeout(left)
            try:
                data = sock.recv(65536)
            except TimeoutError:
                raise RtspError(
                    f"rtsp: no answer to {method} within {self.timeout_s:g} s"
                ) from None
            if not data:
                raise RtspError(f"rtsp: the server closed the connection before answering {method}")
            buf += data

    # -- streaming ----------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            session = self._session
            if session is None:
                self._reopen()
                continue
            try:
                self._serve(session)
            except _LostError as exc:
                self._lose(session, str(exc), teardown=not exc.closed)
            except OSError as exc:
                self._lose(session, f"socket error: {exc}", teardown=False)
            except Exception as exc:  # a bug of ours must not end the camera silently
                log.exception("rtsp: %s: receive failed", self.name)
                self._lose(session, f"{type(exc).__name__}: {exc}", teardown=True)

    def _reopen(self) -> None:
        now = time.monotonic()
        if now < self._retry_at_s:
            self._stop.wait(min(0.1, self._retry_at_s - now))
            return
        try:
            self._session = self._open()
        except RtspError as exc:
            self._retry_at_s = time.monotonic() + self.retry_s
            log.debug("rtsp: %s: set-up again failed: %s", self.name, exc)
            return
        since = self._lost_since_s
        log.warning(
            "rtsp: %s: stream back after %.1f s", self.name, time.monotonic() - (since or now)
        )
        self._lost_since_s = None

    def _lose(self, session: _Session, why: str, *, teardown: bool) -> None:
        self.counters["losses"] += 1
        self.error = why
        self._session = None
        self._lost_since_s = time.monotonic()
        self._retry_at_s = self._lost_since_s + self.retry_s
        log.warning(
            "rtsp: %s: stream lost: %s; setting it up again every %g s",
            self.name,
            why,
            self.retry_s,
        )
        self._end(session, teardown=teardown)

    def _end(self, s: _Session, *, teardown: bool) -> None:
        if teardown:
            with contextlib.suppress(OSError):
                self._cseq += 1
                s.sock.settimeout(0.5)
                uri = s.track.session_url
                s.sock.sendall(
                    format_request(
                        "TEARDOWN",
                        uri,
                        self._cseq,
                        self._headers("TEARDOWN", uri, {"Session": s.sid}),
                    )
                )
                s.sock.recv(4096)  # its answer, or the close; the deadline bounds the wait
        for sock in s.sockets():
            sock.close()

    def _serve(self, s: _Session) -> None:
        """One turn: what the sockets have (0.1 s at most), then the keep-alive and stall."""
        readable, _, _ = select.select(s.sockets(), [], [], 0.1)
        for r in readable:
            if r is s.sock:
                self._control(s)
            elif r is s.rtp:
                data, addr = r.recvfrom(65536)
                if addr[0] != s.server_host:
                    self.counters["foreign"] += 1
                else:
                    self._rtp(s, data)
            else:
                r.recv(65536)
                self.counters["rtcp"] += 1
        now = time.monotonic()
        if s.keepalive_cseq is not None and now - s.keepalive_sent_s > s.timeout_s / 2:
            raise _LostError(f"no answer to {s.keepalive} within {s.timeout_s / 2:g} s")
        if now >= s.keepalive_due_s and s.keepalive_cseq is None:
            self._cseq += 1
            s.keepalive_cseq, s.keepalive_sent_s = self._cseq, now
            s.keepalive_due_s = now + s.timeout_s / 2
            uri = s.track.session_url
            s.sock.sendall(
                format_request(
                    s.keepalive,
                    uri,
                    self._cseq,
                    self._headers(s.keepalive, uri, {"Session": s.sid}),
                )
            )
            self.counters["keepalives"] += 1
        if now - s.last_rtp_s > self.stall_s:
            hint = "" if self.url.tcp else " (UDP blocked on the way? try ?transport=tcp)"
            if self.counters["foreign"]:
                hint += f" ({self.counters['foreign']} packets from other addresses dropped)"
            raise _LostError(f"no RTP for {self.stall_s:g} s{hint}")

    def _control(self, s: _Session) -> None:
        data = s.sock.recv(65536)
        if not data:
            raise _LostError("the server closed the connection", closed=True)
        s.buf += data
        while True:
            try:
                item = take_message(s.buf)
            except RtspError:
                self.counters["bad_bytes"] += skip_garbage(s.buf)
                continue
            if item is None:
                return
            if isinstance(item, Interleaved):
                if item.channel == s.channel:
                    self._rtp(s, item.data)
                else:
                    self.counters["rtcp"] += 1
            elif isinstance(item, RtspResponse):
                if s.keepalive_cseq is not None and item.cseq in (s.keepalive_cseq, None):
                    s.keepalive_cseq = None
                    if item.status != 200:
                        raise _LostError(f"{s.keepalive} answered {item.status} {item.reason}")
            else:  # a request of the server's (ANNOUNCE, ...): not served by this client
                s.sock.sendall(format_response(501, "Not Implemented", item.cseq))

    def _rtp(self, s: _Session, data: bytes) -> None:
        if len(data) < 2 or data[1] & 0x7F != s.track.payload_type:
            self.counters["wrong_payload"] += 1
            return
        self.counters["rtp"] += 1
        s.last_rtp_s = time.monotonic()
        self.receiver.feed(data)
