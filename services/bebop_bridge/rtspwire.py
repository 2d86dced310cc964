"""RTSP 1.0 (RFC 2326) on the wire, for both ends: messages, URL, Transport, Session, SDP, auth.

Pure parsing and formatting (and the RTP/RTCP port pair), shared by the client
(``services.bebop_bridge.rtsp``) and the fake autopilot's server. Every parser takes
untrusted bytes: a malformed input is a ``ValueError`` or ``RtspError`` naming what is
wrong in one line, never a crash.
"""

from __future__ import annotations

import base64
import hashlib
import logging
import os
import re
import socket
import struct
import urllib.parse
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

RTSP_VERSION = "RTSP/1.0"
DEFAULT_PORT = 554
#: Session timeout when the server names none (RFC 2326 12.37), seconds.
DEFAULT_SESSION_TIMEOUT_S = 60
#: Largest head (start line and headers) and body accepted, bytes.
MAX_HEAD_BYTES = 16_384
MAX_BODY_BYTES = 65_536
USER_AGENT = "helipad-rtsp/1"
METHODS = ("OPTIONS", "DESCRIBE", "SETUP", "PLAY", "PAUSE", "GET_PARAMETER", "TEARDOWN")
_INTERLEAVED = struct.Struct("!cBH")  # '$', channel, length


class RtspError(ConnectionError):
    """The stream cannot be had; the message is one line naming why."""


# -- messages ---------------------------------------------------------------------------


class _Message:
    """What requests and responses share: headers (keys lower-case) and their CSeq."""

    headers: dict[str, str]

    @property
    def cseq(self) -> int | None:
        """The CSeq header as a number; None when missing or not a number."""
        text = self.headers.get("cseq", "").strip()
        return int(text) if text.isdigit() else None


@dataclass(frozen=True)
class RtspRequest(_Message):
    method: str
    uri: str
    headers: dict[str, str]
    body: bytes = b""


@dataclass(frozen=True)
class RtspResponse(_Message):
    status: int
    reason: str
    headers: dict[str, str]
    body: bytes = b""


@dataclass(frozen=True)
class Interleaved:
    """``$``-framed data in the RTSP connection (RFC 2326 10.12)."""

    channel: int
    data: bytes


def format_request(
    method: str, uri: str, cseq: int, headers: dict[str, str] | None = None
) -> bytes:
    lines = [f"{method} {uri} {RTSP_VERSION}", f"CSeq: {cseq}", f"User-Agent: {USER_AGENT}"]
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def format_response(
    status: int,
    reason: str,
    cseq: int | None,
    headers: dict[str, str] | None = None,
    body: bytes = b"",
) -> bytes:
    lines = [f"{RTSP_VERSION} {status} {reason}"]
    if cseq is not None:
        lines.append(f"CSeq: {cseq}")
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
    if body:
        lines.append(f"Content-Length: {len(body)}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode() + body


def parse_head(head: bytes) -> tuple[tuple[str, str, str], dict[str, str]]:
    """The start line's three parts and the headers of one message head (no blank line).

    Raises
    ------
    RtspError
        If it is not text in RTSP's shape (a start line, then ``Name: value`` lines).
    """
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        raise RtspError("rtsp: a reply that is not text") from None
    lines = text.split("\r\n") if "\r\n" in text else text.split("\n")
    parts = lines[0].split(" ", 2)
    if len(parts) != 3 or not all(parts):
        raise RtspError(f"rtsp: bad start line {lines[0][:60]!r}")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        if line[:1] in (" ", "\t") and headers:  # a folded continuation line
            last = next(reversed(headers))
            headers[last] += " " + line.strip()
            continue
        name, sep, value = line.partition(":")
        key = name.strip().lower()
        if not sep or not key or " " in key:
            raise RtspError(f"rtsp: bad header line {line[:60]!r}")
        if key in headers:  # repeated: one per line for challenges, else a list (RFC 2616 4.2)
            value = headers[key] + ("\n" if key == "www-authenticate" else ", ") + value.strip()
        headers[key] = value.strip()
    return (parts[0], parts[1], parts[2]), headers


def take_message(buf: bytearray) -> RtspRequest | RtspResponse | Interleaved | None:
    """Take one message (or interleaved frame) off the front of ``buf``; None if incomplete.

    Raises
    ------
    RtspError
        For bytes that start neither a message nor a frame, an over-long head or body, or
        a start line or header that is not RTSP's; nothing is taken then.
    """
    if not buf:
        return None
    if buf[0] == 0x24:  # '$'
        if len(buf) < _INTERLEAVED.size:
            return None
        _, channel, size = _INTERLEAVED.unpack_from(buf, 0)
        end = _INTERLEAVED.size + size
        if len(buf) < end:
            return None
        data = bytes(buf[_INTERLEAVED.size : end])
        del buf[:end]
        return Interleaved(channel, data)
    first = bytes(buf[:8])
    starts_ok = first.startswith(b"RTSP/"[: len(first)]) or re.match(rb"[A-Z_]{1,8}", first)
    if not starts_ok:
        raise RtspError(f"rtsp: garbage {first!r}")
    end = buf.find(b"\r\n\r\n")
    sep = 4
    if end < 0:
        end, sep = buf.find(b"\n\n"), 2
    if end < 0:
        if len(buf) > MAX_HEAD_BYTES:
            raise RtspError("rtsp: a message head over 16 KiB")
        return None
    start, headers = parse_head(bytes(buf[:end]))
    is_response = start[0].startswith("RTSP/")
    if is_response and (not start[1].isdigit() or len(start[1]) != 3):
        raise RtspError(f"rtsp: bad status {start[1][:10]!r}")
    if not is_response and not start[2].startswith("RTSP/"):
        raise RtspError(f"rtsp: not an RTSP request ({start[2][:20]!r})")
    length = headers.get("content-length", "0").strip()
    if not length.isdigit() or int(length) > MAX_BODY_BYTES:
        raise RtspError(f"rtsp: bad Content-Length {length[:20]!r}")
    total = end + sep + int(length)
    if len(buf) < total:
        return None
    body = bytes(buf[end + sep : total])
    del buf[:total]
    if is_response:
        return RtspResponse(int(start[1]), start[2], headers, body)
    return RtspRequest(start[0], start[1], headers, body)


def skip_garbage(buf: bytearray) -> int:
    """Drop bytes up to the next ``$`` or ``RTSP/`` (after the first); returns how many."""
    hits = [i for i in (buf.find(b"$", 1), buf.find(b"RTSP/", 1)) if i > 0]
    n = min(hits) if hits else len(buf)
    del buf[:n]
    return n


# -- URL, transport, session ----------------------------------------------------------


@dataclass(frozen=True)
class RtspUrl:
    """``rtsp://[user:pass@]HOST[:PORT]/PATH[?QUERY]``; ``?transport=tcp`` is ours, not sent."""

    host: str
    port: int
    path: str
    user: str = ""
    password: str = field(default="", repr=False)
    tcp: bool = False
    query: str = ""

    @property
    def request_url(self) -> str:
        """The URL as sent to the server (no credentials, no ``transport=``)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"rtsp://{host}:{self.port}{self.path}" + (f"?{self.query}" if self.query else "")


def parse_rtsp_url(text: str) -> RtspUrl:
    """Parse an ``rtsp://`` camera URL.

    Raises
    ------
    ValueError
        If it is not ``rtsp://HOST[:PORT]/PATH`` or ``transport=`` is not udp or tcp.
    """
    s = redact(text)
    text = text.strip()
    if not s.lower().startswith("rtsp://"):
        raise ValueError(f"camera: {s!r} is not rtsp://HOST[:PORT]/PATH")
    u = urllib.parse.urlsplit(text)
    try:
        port = u.port or DEFAULT_PORT
    except ValueError:
        raise ValueError(f"camera: {s!r} has a bad port") from None
    if not u.hostname:
        raise ValueError(f"camera: {s!r} names no host")
    query = urllib.parse.parse_qsl(u.query, keep_blank_values=True)
    transport = [v.lower() for k, v in query if k == "transport"]
    if transport and transport[-1] not in ("udp", "tcp"):
        raise ValueError(f"camera: transport must be udp or tcp, got {transport[-1]!r}")
    kept = urllib.parse.urlencode([(k, v) for k, v in query if k != "transport"])
    return RtspUrl(
        host=u.hostname,
        port=port,
        path=u.path or "/",
        user=urllib.parse.unquote(u.username or ""),
        password=urllib.parse.unquote(u.password or ""),
        tcp=bool(transport) and transport[-1] == "tcp",
        query=kept,
    )


@dataclass(frozen=True)
class Transport:
    """One ``Transport`` header choice (RFC 2326 12.39), the parts unicast RTP needs."""

    tcp: bool
    unicast: bool = True
    client_port: tuple[int, int] | None = None
    server_port: tuple[int, int] | None = None
    interleaved: tuple[int, int] | None = None
    ssrc: int | None = None

    def header(self) -> str:
        parts = [
            "RTP/AVP/TCP" if self.tcp else "RTP/AVP",
            "unicast" if self.unicast else "multicast",
        ]
        for name in ("client_port", "server_port", "interleaved"):
            pair = getattr(self, name)
            if pair is not None:
                parts.append(f"{name}={pair[0]}-{pair[1]}")
        if self.ssrc is not None:
            parts.append(f"ssrc={self.ssrc:08X}")
        return ";".join(parts)


def _pair(name: str, value: str, hi: int) -> tuple[int, int]:
    a, sep, b = value.partition("-")
    if not a.isdigit() or (sep and not b.isdigit()):
        raise ValueError(f"transport: bad {name} {value!r}")
    lo_v, hi_v = int(a), int(b) if sep else int(a) + 1
    if not (0 <= lo_v <= hi and 0 <= hi_v <= hi):
        raise ValueError(f"transport: {name} {value!r} out of range")
    return lo_v, hi_v


def parse_transport(value: str) -> Transport:
    """The first choice of a ``Transport`` header that is RTP.

    Raises
    ------
    ValueError
        If no choice is RTP/AVP, or a port pair, channel pair or ssrc is malformed.
    """
    for choice in value.split(","):
        parts = [p.strip() for p in choice.split(";") if p.strip()]
        if not parts or not parts[0].upper().startswith("RTP/AVP"):
            continue
        proto = parts[0].upper()
        if proto not in ("RTP/AVP", "RTP/AVP/UDP", "RTP/AVP/TCP"):
            continue
        kw: dict[str, object] = {"tcp": proto.endswith("/TCP"), "unicast": True}
        for p in parts[1:]:
            key, _, val = p.partition("=")
            key = key.strip().lower()
            if key in ("unicast", "multicast"):
                kw["unicast"] = key == "unicast"
            elif key in ("client_port", "server_port"):
                kw[key] = _pair(key, val.strip(), 65535)
            elif key == "interleaved":
                kw[key] = _pair(key, val.strip(), 255)
            elif key == "ssrc":
                try:
                    kw["ssrc"] = int(val.strip(), 16) & 0xFFFFFFFF
                except ValueError:
                    raise ValueError(f"transport: bad ssrc {val!r}") from None
        return Transport(**kw)  # type: ignore[arg-type]
    raise ValueError(f"transport: no RTP/AVP choice in {value[:80]!r}")


def parse_session(value: str) -> tuple[str, int]:
    """``Session: ID[;timeout=S]`` -> (id, timeout s).

    Raises
    ------
    ValueError
        If the id is empty or not one token, or the timeout is not a positive integer.
    """
    sid, _, rest = value.partition(";")
    sid = sid.strip()
    if not sid or not re.fullmatch(r"[\w$\-.+]+", sid):
        raise ValueError(f"session: bad id {sid[:40]!r}")
    timeout = DEFAULT_SESSION_TIMEOUT_S
    for p in rest.split(";"):
        key, _, val = p.partition("=")
        if key.strip().lower() == "timeout":
            if not val.strip().isdigit() or int(val) <= 0:
                raise ValueError(f"session: bad timeout {val[:20]!r}")
            timeout = int(val)
    return sid, timeout


# -- SDP --------------------------------------------------------------------------------


@dataclass(frozen=True)
class H264Track:
    """The H.264 video of a session description (RFC 4566, RFC 6184 section 8)."""

    control_url: str  # SETUP goes here
    payload_type: int
    clock_hz: int = 90_000
    parameter_sets: tuple[bytes, ...] = ()  # SPS, PPS from sprop-parameter-sets
    packetization_mode: int = 0
    session_url: str = ""  # the aggregate control URL: PLAY, keep-alive and TEARDOWN


def _control_url(control: str, base: str) -> str:
    if control.lower().startswith("rtsp://"):
        return control
    if not control or control == "*":
        return base
    return base + control if base.endswith("/") else f"{base}/{control}"


def parse_sdp(text: str, base_url: str) -> H264Track:
    """The H.264 video track of an SDP; control URLs are resolved against ``base_url``.

    Raises
    ------
    RtspError
        If there is no ``m=video`` with an ``H264/90000`` payload type it lists, or that
        track uses packetization-mode 2 (interleaved, not received here).
    """
    session_control = ""
    media: list[dict[str, object]] = []
    for raw in text.splitlines():
        line = raw.strip()
        if len(line) < 2 or line[1] != "=":
            continue
        kind, value = line[0], line[2:]
        if kind == "m":
            parts = value.split()
            media.append({"type": parts[0] if parts else "", "fmts": parts[3:], "attrs": []})
        elif kind == "a":
            if media:
                media[-1]["attrs"].append(value)  # type: ignore[attr-defined]
            elif value.startswith("control:"):
                session_control = value[len("control:") :].strip()
    base = _control_url(session_control, base_url) if session_control else base_url
    found = []
    for m in media:
        found.append(str(m["type"]))
        if m["type"] != "video":
            continue
        attrs: list[str] = m["attrs"]  # type: ignore[assignment]
        fmts: list[str] = m["fmts"]  # type: ignore[assignment]
        rtpmap = {}
        for a in attrs:
            hit = re.fullmatch(r"rtpmap:(\d+)\s+([\w.-]+)/(\d+)(/.*)?", a)
            if hit:
                rtpmap[hit[1]] = (hit[2].upper(), int(hit[3]))
        pts = [pt for pt in fmts if rtpmap.get(pt, ("",))[0] == "H264"]
        if not pts:
            found[-1] = "video (" + ",".join(n for n, _ in rtpmap.values()) + ")"
            continue
        pt = pts[0]
        fmtp = {}
        for a in attrs:
            if a.startswith(f"fmtp:{pt} "):
                for kv in a.split(" ", 1)[1].split(";"):
                    k, _, v = kv.partition("=")
                    fmtp[k.strip().lower()] = v.strip()
        mode = fmtp.get("packetization-mode", "0")
        if mode not in ("0", "1"):
            raise RtspError(f"rtsp: H.264 packetization-mode {mode} is not supported")
        control = next(
            (a[len("control:") :].strip() for a in attrs if a.startswith("control:")), ""
        )
        return H264Track(
            control_url=_control_url(control, base),
            payload_type=int(pt),
            clock_hz=rtpmap[pt][1],
            parameter_sets=_sprop(fmtp.get("sprop-parameter-sets", "")),
            packetization_mode=int(mode),
            session_url=base,
        )
    raise RtspError(
        "rtsp: the stream has no H.264 video track (media: " + (", ".join(found) or "none") + ")"
    )


def _sprop(value: str) -> tuple[bytes, ...]:
    """The NAL units of ``sprop-parameter-sets`` (bad base64 ones are left out)."""
    out = []
    for part in value.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            nal = base64.b64decode(part + "=" * (-len(part) % 4), validate=True)
        except ValueError:
            log.warning("rtsp: sprop-parameter-sets entry %r is not base64; skipped", part[:20])
            continue
        if nal and not nal[0] & 0x80:
            out.append(nal)
    return tuple(out)


def build_sdp(host: str, parameter_sets: tuple[bytes, ...], *, payload_type: int = 96) -> str:
    """The SDP of one H.264 track with control ``trackID=0`` (the server's DESCRIBE)."""
    fmtp = ["packetization-mode=1"]
    sps = next((n for n in parameter_sets if n[0] & 0x1F == 7 and len(n) >= 4), None)
    if sps is not None:
        fmtp.append(f"profile-level-id={sps[1:4].hex().upper()}")
    if parameter_sets:
        fmtp.append(
            "sprop-parameter-sets=" + ",".join(base64.b64encode(n).decode() for n in parameter_sets)
        )
    return "\r\n".join(
        [
            "v=0",
            f"o=- 0 0 IN IP4 {host}",
            "s=helipad camera",
            f"c=IN IP4 {host}",
            "t=0 0",
            "a=control:*",
            f"m=video 0 RTP/AVP {payload_type}",
            f"a=rtpmap:{payload_type} H264/90000",
            f"a=fmtp:{payload_type} " + ";".join(fmtp),
            "a=control:trackID=0",
            "",
        ]
    )


# -- authentication ---------------------------------------------------------------------


def parse_challenge(value: str) -> tuple[str, dict[str, str]]:
    """``WWW-Authenticate: Scheme k="v", ...`` -> (scheme lower-case, parameters)."""
    scheme, _, rest = value.strip().partition(" ")
    params = {
        k.lower(): v if v else w
        for k, v, w in re.findall(r'(\w+)\s*=\s*(?:"([^"]*)"|([^\s,]+))', rest)
    }
    return scheme.lower(), params


def authorization(
    challenge: str,
    user: str,
    password: str,
    method: str,
    uri: str,
    *,
    cnonce: str = "",
    nc: int = 1,
) -> str:
    """The ``Authorization`` header answering ``challenge`` (Basic, or Digest MD5, RFC 2617).

    Raises
    ------
    RtspError
        For a scheme or Digest algorithm other than these.
    """
    scheme, p = parse_challenge(challenge)
    if scheme == "basic":
        return "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()
    if scheme != "digest":
        raise RtspError(f"rtsp: authentication scheme {scheme!r} is not supported")
    if p.get("algorithm", "MD5").upper() != "MD5":
        raise RtspError(f"rtsp: Digest algorithm {p['algorithm']!r} is not supported")

    def md5(s: str) -> str:
        return hashlib.md5(s.encode(), usedforsecurity=False).hexdigest()

    realm, nonce = p.get("realm", ""), p.get("nonce", "")
    ha1, ha2 = md5(f"{user}:{realm}:{password}"), md5(f"{method}:{uri}")
    fields = [f'username="{user}"', f'realm="{realm}"', f'nonce="{nonce}"', f'uri="{uri}"']
    qops = [q.strip() for q in p.get("qop", "").split(",")]
    if "auth" in qops:
        cnonce = cnonce or os.urandom(8).hex()
        response = md5(f"{ha1}:{nonce}:{nc:08x}:{cnonce}:auth:{ha2}")
        fields += ["qop=auth", f"nc={nc:08x}", f'cnonce="{cnonce}"']
    else:
        response = md5(f"{ha1}:{nonce}:{ha2}")
    fields.append(f'response="{response}"')
    if "opaque" in p:
        fields.append(f'opaque="{p["opaque"]}"')
    return "Digest " + ", ".join(fields)


def redact(url: str) -> str:
    """``url`` with any password replaced by ``***`` (for logs and errors)."""
    return re.sub(r"^(rtsp://[^:/@]*):[^@/]*@", r"\1:***@", url.strip(), flags=re.IGNORECASE)


def pick_challenge(value: str) -> str:
    """The challenge to answer among a ``WWW-Authenticate`` header's lines: Digest first."""
    lines = [line.strip() for line in value.split("\n") if line.strip()]
    return next((c for c in lines if c.lower().startswith("digest")), lines[0] if lines else "")


def udp_port_pair(host: str) -> tuple[socket.socket, socket.socket]:
    """Two UDP sockets on ``host``, RTP on an even port and RTCP on the next (RFC 3550 11)."""
    for _ in range(64):
        rtp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rtp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        rtp.bind((host, 0))
        port = rtp.getsockname()[1]
        if port % 2 == 0 and port < 65535:
            rtcp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                rtcp.bind((host, port + 1))
            except OSError:
                rtcp.close()
            else:
                rtp.settimeout(1.0)  # reads come after select; the timeout is a backstop
                rtcp.settimeout(1.0)
                return rtp, rtcp
        rtp.close()
    raise RtspError("rtsp: no free even/odd UDP port pair for RTP and RTCP")
