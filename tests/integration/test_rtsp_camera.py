"""The ``mavlink`` backend's ``rtsp://`` camera against real sockets on loopback.

* the fake autopilot's RTSP server (``--rtsp-port``): the backend gets decoded frames over
  RTP/UDP and over RTP interleaved in the RTSP connection, keeps its session alive past
  the session timeout, tears it down on stop, and when the server dies mid-stream reports
  the loss, does not hang, and picks the stream up again once a server is back;
* the server's answers to bad requests, from a raw socket;
* scripted servers for what a camera can get wrong: silence, garbage, 404, 401 (and the
  Digest answer to it), 454, an SDP without H.264, a close before the answer, a stream
  that stops while the connection stays up.
"""

from __future__ import annotations

import contextlib
import hashlib
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from services.bebop_bridge.mavlink import MavlinkBackend, MavlinkOptions
from services.bebop_bridge.rtsp import RtspCamera, RtspError
from services.bebop_bridge.rtspwire import (
    RtspRequest,
    RtspResponse,
    build_sdp,
    format_request,
    format_response,
    take_message,
)
from services.common.procs import free_tcp_port, free_udp_port, wait_for_tcp
from services.fake_autopilot import FakeAutopilot, FakeAutopilotConfig
from services.fake_autopilot.__main__ import main as fake_autopilot_main
from tests.integration.conftest import Processes

pytestmark = pytest.mark.integration


def _wait(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _fake(rtsp_port: int = 0, session_timeout_s: int = 60) -> FakeAutopilot:
    return FakeAutopilot(
        FakeAutopilotConfig(
            connect=f"udpout:127.0.0.1:{free_udp_port()}",
            video_to="",
            rtsp_port=rtsp_port,
            rtsp_session_timeout_s=session_timeout_s,
            render=False,
        )
    )


@contextlib.contextmanager
def _backend(camera: str) -> Iterator[MavlinkBackend]:
    backend = MavlinkBackend(
        MavlinkOptions(connect=f"udp:127.0.0.1:{free_udp_port()}", camera=camera)
    )
    backend.start()
    try:
        yield backend
    finally:
        backend.stop()


def _frames(backend: MavlinkBackend, n: int, timeout_s: float) -> list[np.ndarray]:
    got: list[np.ndarray] = []

    def more() -> bool:
        got.extend(f.image for f in backend.poll().frames)
        return len(got) >= n

    _wait(more, timeout_s, f"{n} frames")
    return got


# -- against the fake autopilot's server --------------------------------------------------


@pytest.mark.timeout(30)
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_the_backend_gets_decoded_frames_from_the_fake_autopilot_over_rtsp(
    transport: str,
) -> None:
    with _fake() as fake:
        server = fake.rtsp
        assert server is not None
        url = server.url + ("?transport=tcp" if transport == "tcp" else "")
        with _backend(url) as backend:
            frames = _frames(backend, 15, 8.0)
            assert server.playing
            assert server.counters["sessions"] == 1
        assert all(f.shape == (480, 856) and f.dtype == np.uint8 for f in frames)
        assert len({f.tobytes() for f in frames}) > 1  # a moving picture, not one frame again
        assert backend.camera_losses == 0
        _wait(lambda: server.counters["teardowns"] == 1, 2.0, "TEARDOWN on stop")
        assert not server.playing


@pytest.mark.timeout(30)
def test_the_session_is_kept_alive_past_the_servers_timeout() -> None:
    with _fake(session_timeout_s=2) as fake:
        assert fake.rtsp is not None
        camera = RtspCamera(fake.rtsp.url + "?transport=tcp")  # answers among the data
        camera.start()
        try:
            time.sleep(3.5)
            assert camera.counters["keepalives"] >= 3
            assert camera.counters["losses"] == 0 and fake.rtsp.counters["expired"] == 0
            assert fake.rtsp.playing
            decoded = camera.receiver.frames_decoded
            _wait(lambda: camera.receiver.frames_decoded > decoded, 2.0, "more frames")
        finally:
            camera.close()


@pytest.mark.timeout(30)
@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_a_server_dying_mid_stream_is_reported_and_the_stream_comes_back(
    transport: str, caplog: pytest.LogCaptureFixture
) -> None:
    port = free_tcp_port()
    url = f"rtsp://127.0.0.1:{port}/camera" + ("?transport=tcp" if transport == "tcp" else "")
    fake = _fake(rtsp_port=port)
    try:
        with _backend(url) as backend:
            _frames(backend, 5, 8.0)
            fake.close()
            _wait(lambda: backend.camera_losses == 1, 3.0, "the loss reported")
            assert any("stream lost" in r.getMessage() for r in caplog.records)
            backend.poll()
            time.sleep(0.3)
            assert backend.poll().frames == []  # nothing flows from a dead server
            fake = _fake(rtsp_port=port)  # the camera is back (rebooted)
            _frames(backend, 5, 8.0)
            t0 = time.monotonic()
        assert time.monotonic() - t0 < 4.0  # stop does not hang
    finally:
        fake.close()


@pytest.mark.timeout(40)
def test_helipad_fake_autopilot_serves_its_camera_with_rtsp_port(processes: Processes) -> None:
    port = free_tcp_port()
    args = ["--connect", f"udpout:127.0.0.1:{free_udp_port()}", "--video-to", ""]
    fake = processes.start(
        "fake-autopilot",
        ["-m", "services.fake_autopilot", *args, "--rtsp-port", str(port), "--test-pattern"],
    )
    wait_for_tcp(port, fake.popen, 20.0)
    camera = RtspCamera(f"rtsp://127.0.0.1:{port}/camera")
    camera.start()
    try:
        _wait(lambda: camera.receiver.frames_decoded >= 5, 8.0, "5 frames")
    finally:
        camera.close()
    assert fake.terminate() == 0, fake.log()[-2000:]


def test_a_bad_rtsp_port_is_refused_at_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert fake_autopilot_main(["--rtsp-port", "70000", "--video-to", ""]) == 2
    assert "--rtsp-port: must be in [0, 65535]" in capsys.readouterr().err
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        link = f"udpout:127.0.0.1:{free_udp_port()}"
        code = fake_autopilot_main(["--rtsp-port", str(port), "--video-to", "", "--connect", link])
    assert code == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"fake-autopilot: cannot open RTSP port {port}:") and "\n" not in err


def _raw_exchange(port: int, requests: list[bytes]) -> list[RtspResponse | None]:
    """Send each request on one connection; its answer, or None once the server closed."""
    out: list[RtspResponse | None] = []
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
        buf = bytearray()
        for raw in requests:
            s.sendall(raw)
            while True:
                msg = take_message(buf)
                if isinstance(msg, RtspResponse):
                    out.append(msg)
                    break
                data = s.recv(65536)
                if not data:
                    out.append(None)
                    break
                buf += data
    return out


@pytest.mark.timeout(30)
def test_the_fake_autopilots_server_refuses_bad_requests_with_the_rfc_codes() -> None:
    with _fake() as fake:
        assert fake.rtsp is not None
        url = fake.rtsp.url
        track = f"{url}/trackID=0"
        answers = _raw_exchange(
            fake.rtsp.port,
            [
                format_request("OPTIONS", url, 1),
                format_request("DESCRIBE", url.replace("/camera", "/nope"), 2),
                format_request("PLAY", url, 3, {"Session": "deadbeef"}),
                format_request("SETUP", track, 4, {"Transport": "RTP/AVP;multicast"}),
                format_request("SETUP", track, 5, {"Transport": "RAW/RAW/UDP"}),
                format_request("RECORD", url, 6),
                b"OPTIONS " + url.encode() + b" RTSP/1.0\r\n\r\n",  # no CSeq
                format_request("DESCRIBE", url, 8),
                b"\x16\x03\x01 a TLS hello is not RTSP\r\n\r\n",
            ],
        )
    codes = [a.status if a is not None else None for a in answers]
    assert codes == [200, 404, 454, 461, 461, 501, 400, 200, 400]
    assert "DESCRIBE" in answers[0].headers["public"]  # type: ignore[union-attr]
    sdp = answers[7].body.decode()  # type: ignore[union-attr]
    assert "H264/90000" in sdp and "sprop-parameter-sets=" in sdp


# -- scripted servers -----------------------------------------------------------------------

Answer = Callable[[RtspRequest], "bytes | None"]


class Scripted:
    """A one-port TCP server answering each request with ``answer(request)``: bytes to send,
    b"" to close the connection, None to stay silent."""

    def __init__(self, answer: Answer) -> None:
        self.answer = answer
        self.requests: list[RtspRequest] = []
        self._listen = socket.create_server(("127.0.0.1", 0))
        self._listen.settimeout(0.2)
        self.port = self._listen.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listen.accept()
            except TimeoutError:
                continue
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.2)
        buf = bytearray()
        with conn:
            while not self._stop.is_set():
                msg = take_message(buf)
                if isinstance(msg, RtspRequest):
                    self.requests.append(msg)
                    reply = self.answer(msg)
                    if reply == b"":
                        return
                    if reply:
                        conn.sendall(reply)
                    continue
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return
                buf += data

    def url(self, userinfo: str = "") -> str:
        return f"rtsp://{userinfo}127.0.0.1:{self.port}/cam"

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._listen.close()


def _ok(req: RtspRequest, headers: dict[str, str] | None = None, body: bytes = b"") -> bytes:
    return format_response(200, "OK", req.cseq, headers, body)


def _camera(
    *,
    describe: Callable[[RtspRequest], bytes | None] | None = None,
    setup: Callable[[RtspRequest], bytes | None] | None = None,
    play: Callable[[RtspRequest], bytes | None] | None = None,
) -> Answer:
    """A well-behaved camera's answers, any method's replaced by the one given."""
    sdp = build_sdp("127.0.0.1", ()).encode()

    def answer(req: RtspRequest) -> bytes | None:
        if req.method == "DESCRIBE" and describe is not None:
            return describe(req)
        if req.method == "SETUP" and setup is not None:
            return setup(req)
        if req.method == "PLAY" and play is not None:
            return play(req)
        if req.method == "DESCRIBE":
            return _ok(req, {"Content-Type": "application/sdp"}, sdp)
        if req.method == "SETUP":
            transport = req.headers["transport"]
            return _ok(req, {"Session": "s1;timeout=30", "Transport": transport})
        return _ok(req, {"Public": "OPTIONS, DESCRIBE, SETUP, PLAY, TEARDOWN"})

    return answer


def _start_error(answer: Answer, **kw: float) -> str:
    server = Scripted(answer)
    try:
        camera = RtspCamera(server.url(), timeout_s=kw.get("timeout_s", 1.0))
        t0 = time.monotonic()
        with pytest.raises(RtspError) as err:
            camera.start()
        assert time.monotonic() - t0 < 3.0  # never a hang
        camera.close()
        return str(err.value)
    finally:
        server.close()


@pytest.mark.timeout(20)
@pytest.mark.parametrize(
    ("answer", "match"),
    [
        (lambda req: None, "no answer to OPTIONS within 1 s"),
        (lambda req: b"", "closed the connection before answering OPTIONS"),
        (lambda req: b"\x00\x01\x02binary garbage\r\n\r\n", "garbage"),
        (lambda req: b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\n\r\n", "not an RTSP"),
        (
            _camera(describe=lambda req: format_response(404, "Not Found", req.cseq)),
            "DESCRIBE rtsp://127.0.0.1:.*/cam: 404 Not Found",
        ),
        (
            _camera(
                describe=lambda req: format_response(
                    401, "Unauthorized", req.cseq, {"WWW-Authenticate": 'Basic realm="c"'}
                )
            ),
            "401 Unauthorized \\(credentials",
        ),
        (
            _camera(play=lambda req: format_response(454, "Session Not Found", req.cseq)),
            "PLAY .*454",
        ),
        (
            _camera(
                describe=lambda req: _ok(
                    req,
                    {"Content-Type": "application/sdp"},
                    b"v=0\r\nm=video 0 RTP/AVP 26\r\na=rtpmap:26 JPEG/90000\r\n",
                )
            ),
            "no H.264 video track",
        ),
        (
            _camera(describe=lambda req: _ok(req, {"Content-Type": "text/html"}, b"<html>")),
            "not an SDP",
        ),
        (
            _camera(setup=lambda req: _ok(req, {"Transport": "RTP/AVP;unicast"})),
            "SETUP answer: session",
        ),
    ],
)
def test_a_camera_that_refuses_or_babbles_is_a_one_line_error(answer: Answer, match: str) -> None:
    message = _start_error(answer)
    assert re.search(match, message), message
    assert "\n" not in message


def test_an_unreachable_camera_fails_the_backend_start_in_one_line() -> None:
    port = free_tcp_port()  # nobody listens
    backend = MavlinkBackend(
        MavlinkOptions(
            connect=f"udp:127.0.0.1:{free_udp_port()}",
            camera=f"rtsp://admin:hunter2@127.0.0.1:{port}/live",
        )
    )
    with pytest.raises(ConnectionError) as err:
        backend.start()
    message = str(err.value)
    assert "cannot connect to 127.0.0.1" in message and "\n" not in message
    assert "hunter2" not in message and "admin:***@" in message


@pytest.mark.timeout(20)
def test_digest_credentials_from_the_url_answer_the_challenge() -> None:
    realm, nonce = "cam", "0123abcd"

    def md5(s: str) -> str:
        return hashlib.md5(s.encode()).hexdigest()

    def check(req: RtspRequest) -> bytes | None:
        auth = req.headers.get("authorization", "")
        fields = dict(re.findall(r'(\w+)="([^"]*)"', auth))
        ha1 = md5(f"{fields.get('username')}:{realm}:secret")
        want = md5(f"{ha1}:{nonce}:{md5(req.method + ':' + fields.get('uri', ''))}")
        if fields.get("username") != "admin" or fields.get("response") != want:
            challenge = f'Digest realm="{realm}", nonce="{nonce}"'
            return format_response(401, "Unauthorized", req.cseq, {"WWW-Authenticate": challenge})
        return None

    base = _camera()

    def answer(req: RtspRequest) -> bytes | None:
        refused = check(req) if req.method != "OPTIONS" else None
        return refused if refused is not None else base(req)

    server = Scripted(answer)
    try:
        wrong = RtspCamera(server.url("admin:guess@"), timeout_s=1.0)
        with pytest.raises(RtspError, match="401"):
            wrong.start()
        wrong.close()
        camera = RtspCamera(server.url("admin:secret@"), timeout_s=1.0, stall_s=30.0)
        camera.start()
        camera.close()
        methods = [r.method for r in server.requests if "authorization" in r.headers]
        assert {"DESCRIBE", "SETUP", "PLAY", "TEARDOWN"} <= set(methods)
    finally:
        server.close()


@pytest.mark.timeout(20)
def test_a_stream_that_stops_while_the_connection_stays_up_is_a_counted_loss() -> None:
    server = Scripted(_camera())  # answers everything, never sends RTP
    try:
        camera = RtspCamera(server.url(), timeout_s=1.0, stall_s=0.5, retry_s=0.2)
        camera.start()
        try:
            _wait(lambda: camera.counters["losses"] >= 2, 5.0, "two losses")
            assert camera.error.startswith("no RTP for 0.5 s")
            assert camera.counters["sessions"] >= 2  # set up again after each
            assert any(r.method == "TEARDOWN" for r in server.requests)
        finally:
            t0 = time.monotonic()
            camera.close()
            assert time.monotonic() - t0 < 3.0
    finally:
        server.close()


@pytest.mark.timeout(20)
def test_a_camera_without_cseq_and_with_its_own_content_base_is_played_at_that_base() -> None:
    sdp = build_sdp("127.0.0.1", ()).encode()
    base = _camera()

    def answer(req: RtspRequest) -> bytes | None:
        headers = {"Content-Type": "application/sdp", "Content-Base": "rtsp://127.0.0.1/b/"}
        reply = _ok(req, headers, sdp) if req.method == "DESCRIBE" else base(req)
        return re.sub(rb"CSeq: \d+\r\n", b"", reply or b"")

    server = Scripted(answer)
    try:
        camera = RtspCamera(server.url(), timeout_s=1.0, stall_s=30.0)
        camera.start()
        camera.close()
    finally:
        server.close()
    uris = {r.method: r.uri for r in server.requests}
    assert uris["SETUP"] == "rtsp://127.0.0.1/b/trackID=0"
    assert uris["PLAY"] == uris["TEARDOWN"] == "rtsp://127.0.0.1/b/"
