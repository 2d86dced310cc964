"""RTSP on the wire (``services.bebop_bridge.rtspwire``): messages, URL, Transport, Session,
SDP and authentication, each with the broken inputs a camera or a network can send."""

from __future__ import annotations

import base64

import pytest

from services.bebop_bridge.mavlink import camera_source
from services.bebop_bridge.rtspwire import (
    Interleaved,
    RtspError,
    RtspRequest,
    RtspResponse,
    Transport,
    authorization,
    build_sdp,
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
)

SPS = bytes.fromhex("6742c01fda0358")
PPS = bytes.fromhex("68ce3c80")

# -- messages ---------------------------------------------------------------------------


def test_a_response_with_a_body_is_taken_whole_and_only_once_complete() -> None:
    raw = format_response(200, "OK", 3, {"Content-Type": "application/sdp"}, b"v=0\r\n")
    buf = bytearray(raw[:-3])
    assert take_message(buf) is None and bytes(buf) == raw[:-3]  # incomplete: nothing taken
    buf += raw[-3:]
    msg = take_message(buf)
    assert isinstance(msg, RtspResponse)
    assert (msg.status, msg.reason, msg.cseq, msg.body) == (200, "OK", 3, b"v=0\r\n")
    assert msg.headers["content-type"] == "application/sdp" and not buf


def test_a_request_round_trips_and_interleaved_frames_are_split_from_messages() -> None:
    rtp = b"\x80\x60" + bytes(20)
    raw = b"$\x00" + len(rtp).to_bytes(2, "big") + rtp
    raw += format_request("GET_PARAMETER", "rtsp://h/cam", 7, {"Session": "ab12"})
    raw += b"$\x01\x00\x02xy"
    buf = bytearray(raw)
    first, second, third = take_message(buf), take_message(buf), take_message(buf)
    assert first == Interleaved(0, rtp)
    assert isinstance(second, RtspRequest)
    assert (second.method, second.uri, second.cseq) == ("GET_PARAMETER", "rtsp://h/cam", 7)
    assert second.headers["session"] == "ab12"
    assert third == Interleaved(1, b"xy") and take_message(buf) is None


def test_an_interleaved_frame_cut_short_waits_for_the_rest() -> None:
    buf = bytearray(b"$\x00\x00\x10abc")
    assert take_message(buf) is None and len(buf) == 7


def test_bare_lf_line_ends_and_folded_headers_are_read() -> None:
    buf = bytearray(b"RTSP/1.0 200 OK\nCSeq: 1\nPublic: OPTIONS,\n DESCRIBE\n\n")
    msg = take_message(buf)
    assert isinstance(msg, RtspResponse) and msg.headers["public"] == "OPTIONS, DESCRIBE"


@pytest.mark.parametrize(
    "raw",
    [
        b"\x00\x01\x02\x03garbage\r\n\r\n",
        b"rtsp/1.0 200 OK\r\n\r\n",  # lower case: no method or version looks like this
        b"RTSP/1.0 2000 OK\r\nCSeq: 1\r\n\r\n",
        b"RTSP/1.0 abc OK\r\nCSeq: 1\r\n\r\n",
        b"RTSP/1.0 200\r\n\r\n",
        b"RTSP/1.0 200 OK\r\nno colon here\r\n\r\n",
        b"RTSP/1.0 200 OK\r\nContent-Length: -5\r\n\r\n",
        b"RTSP/1.0 200 OK\r\nContent-Length: 99999999\r\n\r\n",
        b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\n\r\n",
        b"RTSP/1.0 200 \xff\xfe\r\n\r\n",
    ],
)
def test_garbage_is_a_one_line_error_and_takes_nothing(raw: bytes) -> None:
    buf = bytearray(raw)
    with pytest.raises(RtspError) as err:
        take_message(buf)
    assert "\n" not in str(err.value) and bytes(buf) == raw


def test_a_head_that_never_ends_is_refused_past_16_kib() -> None:
    buf = bytearray(b"RTSP/1.0 200 OK\r\nX: " + b"a" * 20_000)
    with pytest.raises(RtspError, match="16 KiB"):
        take_message(buf)


def test_skipping_garbage_lands_on_the_next_frame_or_message() -> None:
    buf = bytearray(b"\x07\x08junk$\x00\x00\x01z")
    assert skip_garbage(buf) == 6
    assert take_message(buf) == Interleaved(0, b"z")
    buf = bytearray(b"zzRTSP/1.0 200 OK\r\nCSeq: 2\r\n\r\n")
    skip_garbage(buf)
    assert isinstance(take_message(buf), RtspResponse)
    buf = bytearray(b"nothing useful")
    assert skip_garbage(buf) == 14 and not buf


def test_repeated_challenges_are_kept_one_per_line_and_digest_is_picked() -> None:
    raw = (
        b"RTSP/1.0 401 Unauthorized\r\nCSeq: 2\r\n"
        b'WWW-Authenticate: Basic realm="cam"\r\n'
        b'WWW-Authenticate: Digest realm="cam", nonce="n0"\r\n\r\n'
    )
    msg = take_message(bytearray(raw))
    assert isinstance(msg, RtspResponse)
    assert pick_challenge(msg.headers["www-authenticate"]) == 'Digest realm="cam", nonce="n0"'
    assert pick_challenge('Basic realm="x"') == 'Basic realm="x"'
    assert pick_challenge("") == ""


# -- URL --------------------------------------------------------------------------------


def test_an_rtsp_url_gives_host_port_path_credentials_and_transport() -> None:
    u = parse_rtsp_url("rtsp://admin:p%40ss@192.168.144.25:8554/main.264?transport=tcp&ch=1")
    assert (u.host, u.port, u.path, u.user, u.password, u.tcp) == (
        "192.168.144.25",
        8554,
        "/main.264",
        "admin",
        "p@ss",
        True,
    )
    assert u.request_url == "rtsp://192.168.144.25:8554/main.264?ch=1"  # ours is not sent
    d = parse_rtsp_url("RTSP://cam")
    assert (d.port, d.path, d.tcp, d.user) == (554, "/", False, "")
    assert parse_rtsp_url("rtsp://cam/x?transport=UDP").tcp is False


@pytest.mark.parametrize(
    "text",
    [
        "rtsp://",
        "rtsp://:554/x",
        "rtsp://cam:99999/x",
        "rtsp://cam:port/x",
        "http://cam/x",
        "rtsp://cam/x?transport=sctp",
    ],
)
def test_a_bad_rtsp_url_is_a_value_error(text: str) -> None:
    with pytest.raises(ValueError, match="camera"):
        parse_rtsp_url(text)


def test_passwords_never_reach_an_error_or_a_log() -> None:
    assert redact("rtsp://u:secret@cam/x") == "rtsp://u:***@cam/x"
    assert redact("rtsp://cam:554/x") == "rtsp://cam:554/x"
    with pytest.raises(ValueError) as err:
        parse_rtsp_url("rtsp://u:secret@cam/x?transport=quic")
    assert "secret" not in str(err.value)


def test_the_mavlink_camera_takes_rtsp_urls() -> None:
    assert camera_source("rtsp://127.0.0.1:8554/camera") == ("rtsp", "rtsp://127.0.0.1:8554/camera")
    with pytest.raises(ValueError):
        camera_source("rtsp://cam/x?transport=carrier-pigeon")


# -- Transport and Session --------------------------------------------------------------


def test_transport_headers_round_trip() -> None:
    udp = Transport(tcp=False, client_port=(50000, 50001), server_port=(6970, 6971), ssrc=0xAB)
    assert parse_transport(udp.header()) == udp
    tcp = Transport(tcp=True, interleaved=(0, 1))
    assert tcp.header() == "RTP/AVP/TCP;unicast;interleaved=0-1"
    assert parse_transport(tcp.header()) == tcp


def test_the_first_rtp_choice_is_taken_and_a_lone_port_gets_its_pair() -> None:
    t = parse_transport("RAW/RAW/UDP;unicast, RTP/AVP/UDP;unicast;client_port=4588;mode=PLAY")
    assert t.client_port == (4588, 4589) and not t.tcp
    assert parse_transport("RTP/AVP;multicast;ttl=4").unicast is False


@pytest.mark.parametrize(
    "value",
    [
        "",
        "RAW/RAW/UDP;unicast",
        "RTP/AVP;unicast;client_port=abc-def",
        "RTP/AVP;unicast;client_port=1-70000",
        "RTP/AVP/TCP;interleaved=0-300",
        "RTP/AVP;ssrc=zz",
    ],
)
def test_a_bad_transport_is_a_value_error(value: str) -> None:
    with pytest.raises(ValueError, match="transport"):
        parse_transport(value)


def test_session_ids_and_timeouts() -> None:
    assert parse_session("12345678;timeout=30") == ("12345678", 30)
    assert parse_session(" A1b2-c3 ") == ("A1b2-c3", 60)
    for bad in ("", ";timeout=5", "abc;timeout=0", "abc;timeout=x", "a b"):
        with pytest.raises(ValueError, match="session"):
            parse_session(bad)


# -- SDP --------------------------------------------------------------------------------

CAMERA_SDP = (
    "v=0\r\no=- 1 1 IN IP4 192.168.144.25\r\ns=cam\r\nt=0 0\r\n"
    "m=audio 0 RTP/AVP 97\r\na=rtpmap:97 MPEG4-GENERIC/48000/2\r\na=control:track2\r\n"
    "m=video 0 RTP/AVP 98 96\r\na=rtpmap:96 H264/90000\r\n"
    f"a=fmtp:96 packetization-mode=1;sprop-parameter-sets="
    f"{base64.b64encode(SPS).decode()},{base64.b64encode(PPS).decode().rstrip('=')}\r\n"
    "a=rtpmap:98 JPEG/90000\r\na=control:track1\r\n"
)


def test_the_h264_track_is_found_among_others_with_its_parameter_sets() -> None:
    track = parse_sdp(CAMERA_SDP, "rtsp://cam/main")
    assert track.payload_type == 96 and track.clock_hz == 90_000
    assert track.control_url == "rtsp://cam/main/track1"
    assert track.session_url == "rtsp://cam/main"  # PLAY goes to the aggregate
    assert track.parameter_sets == (SPS, PPS)  # unpadded base64 too
    assert track.packetization_mode == 1


@pytest.mark.parametrize(
    ("session_control", "media_control", "base", "want"),
    [
        ("", "track1", "rtsp://cam/main/", "rtsp://cam/main/track1"),
        ("", "rtsp://other/abs", "rtsp://cam/main", "rtsp://other/abs"),
        ("", "*", "rtsp://cam/main", "rtsp://cam/main"),
        ("", "", "rtsp://cam/main", "rtsp://cam/main"),
        ("rtsp://cam/agg/", "trackID=0", "rtsp://cam/main", "rtsp://cam/agg/trackID=0"),
    ],
)
def test_control_urls_resolve_against_the_base(
    session_control: str, media_control: str, base: str, want: str
) -> None:
    sdp = "v=0\r\n" + (f"a=control:{session_control}\r\n" if session_control else "")
    sdp += "m=video 0 RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\n"
    sdp += f"a=control:{media_control}\r\n" if media_control else ""
    track = parse_sdp(sdp, base)
    assert track.control_url == want
    assert track.session_url == (session_control or base)


@pytest.mark.parametrize(
    ("sdp", "match"),
    [
        ("v=0\r\nm=audio 0 RTP/AVP 0\r\na=rtpmap:0 PCMU/8000\r\n", r"media: audio\)"),
        ("v=0\r\nm=video 0 RTP/AVP 26\r\na=rtpmap:26 JPEG/90000\r\n", r"video \(JPEG\)"),
        ("v=0\r\nm=video 0 RTP/AVP 97\r\na=rtpmap:96 H264/90000\r\n", "no H.264"),  # not listed
        ("", r"media: none\)"),
        ("\x00\x01 garbage that is not SDP", "no H.264"),
        (
            "m=video 0 RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\na=fmtp:96 packetization-mode=2\r\n",
            "packetization-mode 2",
        ),
    ],
)
def test_an_sdp_without_a_usable_h264_track_is_a_one_line_error(sdp: str, match: str) -> None:
    with pytest.raises(RtspError, match=match) as err:
        parse_sdp(sdp, "rtsp://cam/x")
    assert "\n" not in str(err.value)


def test_bad_base64_parameter_sets_are_left_out_not_fatal() -> None:
    sdp = (
        "m=video 0 RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\n"
        f"a=fmtp:96 sprop-parameter-sets=!!notbase64!!,{base64.b64encode(PPS).decode()}\r\n"
    )
    assert parse_sdp(sdp, "rtsp://cam/x").parameter_sets == (PPS,)


def test_the_servers_sdp_reads_back_as_its_track() -> None:
    sdp = build_sdp("127.0.0.1", (SPS, PPS))
    assert "profile-level-id=42C01F" in sdp
    track = parse_sdp(sdp, "rtsp://127.0.0.1:8554/camera/")
    assert track.control_url == "rtsp://127.0.0.1:8554/camera/trackID=0"
    assert (track.payload_type, track.parameter_sets) == (96, (SPS, PPS))


# -- authentication ---------------------------------------------------------------------


def test_basic_credentials() -> None:
    header = authorization('Basic realm="cam"', "Aladdin", "open sesame", "DESCRIBE", "rtsp://x")
    assert header == "Basic QWxhZGRpbjpvcGVuIHNlc2FtZQ=="


def test_digest_with_qop_auth_matches_the_rfc_2617_example() -> None:
    challenge = (
        'Digest realm="testrealm@host.com", qop="auth,auth-int", '
        'nonce="dcd98b7102dd2f0e8b11d0f600bfb0c093", opaque="5ccc069c403ebaf9f0171e9517f40e41"'
    )
    header = authorization(
        challenge, "Mufasa", "Circle Of Life", "GET", "/dir/index.html", cnonce="0a4f113b"
    )
    assert 'response="6629fae49393a05397450978507c4ef1"' in header
    assert "qop=auth" in header and "nc=00000001" in header
    assert 'opaque="5ccc069c403ebaf9f0171e9517f40e41"' in header


def test_digest_without_qop_is_the_rfc_2069_form() -> None:
    # md5(md5("u:r:p"):n:md5("DESCRIBE:rtsp://cam/x")), computed independently.
    import hashlib

    def md5(s: str) -> str:
        return hashlib.md5(s.encode()).hexdigest()

    want = md5(f"{md5('u:r:p')}:n:{md5('DESCRIBE:rtsp://cam/x')}")
    header = authorization('Digest realm="r", nonce="n"', "u", "p", "DESCRIBE", "rtsp://cam/x")
    assert f'response="{want}"' in header and "qop" not in header


@pytest.mark.parametrize(
    "challenge", ['Bearer realm="x"', 'Digest realm="r", nonce="n", algorithm=SHA-256']
)
def test_an_unsupported_challenge_is_a_one_line_error(challenge: str) -> None:
    with pytest.raises(RtspError, match="not supported"):
        authorization(challenge, "u", "p", "DESCRIBE", "rtsp://x")


def test_a_missing_or_non_numeric_cseq_is_none() -> None:
    assert RtspResponse(200, "OK", {"cseq": " 12 "}).cseq == 12
    assert RtspResponse(200, "OK", {"cseq": "twelve"}).cseq is None
    assert RtspRequest("OPTIONS", "*", {}).cseq is None
