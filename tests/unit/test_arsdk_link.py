"""The acknowledged-buffer logic (AckQueue) and the discovery handshake."""

import json
import socket
import threading

import pytest

from services.bebop_bridge.arsdk import frames as fr
from services.bebop_bridge.arsdk.discovery import DiscoveryError, DiscoveryServer, discover
from tests.timing import SteppedClock


def make_queue(ack_timeout_s: float = 0.1):
    sent: list[fr.Frame] = []
    clock = SteppedClock()

    def send(datagram: bytes) -> None:
        sent.extend(fr.decode_datagram(datagram).frames)

    return fr.AckQueue(send, ack_timeout_s, clock), sent, clock


def ack_of(frame: fr.Frame) -> fr.Frame:
    return fr.make_ack(frame)


def test_ack_queue_resends_with_the_same_seq_until_acked():
    q, sent, clock = make_queue()
    d = q.submit(11, b"\x01\x00\x01\x00", max_retries=5, name="TakeOff")
    assert len(sent) == 1 and sent[0].type is fr.FrameType.DATA_WITH_ACK
    clock.t_s = 0.05
    q.poll(clock.t_s)
    assert len(sent) == 1  # not yet overdue
    clock.t_s = 0.11
    q.poll(clock.t_s)
    clock.t_s = 0.22
    q.poll(clock.t_s)
    assert len(sent) == 3 and {f.seq for f in sent} == {0}
    assert q.retransmits == 2
    assert q.on_ack(ack_of(sent[0]))
    assert d.wait(0) and d.retries == 2


def test_ack_queue_gives_up_after_max_retries():
    q, sent, clock = make_queue()
    d = q.submit(11, b"x", max_retries=2)
    for k in range(1, 6):
        clock.t_s = 0.11 * k
        q.poll(clock.t_s)
    assert d.done and not d.acked
    assert q.retransmits == 2 and q.failed == 1 and len(sent) == 3


def test_ack_queue_keeps_order_one_frame_in_flight_per_buffer():
    q, sent, _ = make_queue()
    first = q.submit(11, b"first", max_retries=3)
    second = q.submit(11, b"second", max_retries=3)
    other = q.submit(12, b"urgent", max_retries=None)
    assert [f.payload for f in sent] == [b"first", b"urgent"]  # buffer 12 is independent
    assert not q.on_ack(fr.Frame(fr.FrameType.ACK, 139, 9, b"\x09"))  # wrong seq: ignored
    assert q.on_ack(ack_of(sent[0]))
    assert first.acked and not second.done
    assert sent[-1].payload == b"second" and sent[-1].seq == 1
    assert q.on_ack(ack_of(sent[-1])) and second.acked
    assert q.on_ack(ack_of(sent[1])) and other.acked


def test_unbounded_retries_continue_until_reset():
    q, sent, clock = make_queue()
    d = q.submit(12, b"emergency", max_retries=None)
    for k in range(1, 30):
        clock.t_s = 0.11 * k
        q.poll(clock.t_s)
    assert not d.done and len(sent) == 30
    q.reset()
    assert d.done and not d.acked


# --- discovery ------------------------------------------------------------------------------


def test_handshake_exchanges_ports_both_ways():
    seen: dict = {}

    def handler(request, peer):
        seen.update(request, peer=peer)
        return {"status": 0, "c2d_port": 54321, "arstream2_server_stream_port": 5004}

    server = DiscoveryServer("127.0.0.1", 0, handler)
    try:
        reply = discover(
            "127.0.0.1", server.port, d2c_port=43210, stream_port=55004, control_port=55005
        )
    finally:
        server.close()
    assert reply.c2d_port == 54321 and reply.stream_port == 5004
    assert seen["d2c_port"] == 43210 and seen["peer"] == "127.0.0.1"
    assert seen["arstream2_client_stream_port"] == 55004
    assert seen["arstream2_client_control_port"] == 55005
    assert {"controller_type", "controller_name"} <= seen.keys()


def test_handshake_refused_by_status_raises():
    server = DiscoveryServer("127.0.0.1", 0, lambda req, peer: {"status": -1})
    try:
        with pytest.raises(DiscoveryError, match="refused"):
            discover("127.0.0.1", server.port, d2c_port=43210)
    finally:
        server.close()


def test_handshake_with_nobody_listening_raises_discovery_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DiscoveryError):
        discover("127.0.0.1", port, d2c_port=43210, timeout_s=0.5)


def serve_once(reply: bytes) -> int:
    """A TCP peer that reads one request and answers ``reply`` raw."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def run() -> None:
        conn, _ = srv.accept()
        with conn:
            conn.recv(4096)
            conn.sendall(reply)
        srv.close()

    threading.Thread(target=run, daemon=True).start()
    return srv.getsockname()[1]


@pytest.mark.parametrize(
    "reply",
    [b"not json\0", b"[1, 2]\0", b"", json.dumps({"status": 0, "c2d_port": "x"}).encode() + b"\0"],
)
def test_malformed_drone_answers_raise_discovery_error(reply):
    port = serve_once(reply)
    with pytest.raises(DiscoveryError):
        discover("127.0.0.1", port, d2c_port=43210, timeout_s=1.0)


def test_server_answers_malformed_requests_with_an_error_status():
    def handler(request, peer):
        return {"status": 0, "c2d_port": int(request["d2c_port"])}

    server = DiscoveryServer("127.0.0.1", 0, handler)
    try:
        with socket.create_connection(("127.0.0.1", server.port), timeout=2) as s:
            s.sendall(b"{broken\0")
            answer = s.recv(4096)
    finally:
        server.close()
    assert json.loads(answer.rstrip(b"\0")) == {"status": -1}
    assert server.rejected == 1


def test_discover_validates_its_ports():
    with pytest.raises(DiscoveryError, match="d2c_port"):
        discover("127.0.0.1", 1, d2c_port=70000)
