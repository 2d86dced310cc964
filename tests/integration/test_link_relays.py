"""The link relays of the fault benchmarks: the UDP one loses datagrams and answers back,
the TCP one keeps its stream whole under loss (a lost segment costs a retransmission)."""

from __future__ import annotations

import socket

import pytest

from services.bench.linkrelay import Faults, LinkRelay, UdpRelay

pytestmark = pytest.mark.integration


def test_the_udp_relay_drops_its_share_and_relays_replies_to_the_client():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind(("127.0.0.1", 0))
        server.settimeout(2.0)
        with (
            UdpRelay(server.getsockname()[1], seed=1) as relay,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client,
        ):
            client.settimeout(2.0)
            client.sendto(b"hello", ("127.0.0.1", relay.port))
            data, addr = server.recvfrom(100)
            server.sendto(b"back:" + data, addr)
            assert client.recvfrom(100)[0] == b"back:hello"
            relay.faults.loss = 0.5
            for i in range(200):
                client.sendto(i.to_bytes(2, "big"), ("127.0.0.1", relay.port))
            got = set()
            server.settimeout(0.5)
            try:
                while True:
                    got.add(int.from_bytes(server.recvfrom(100)[0], "big"))
            except TimeoutError:
                pass
    assert relay.dropped + len(got) == 200
    assert 60 < relay.dropped < 140, relay.dropped


def test_the_tcp_relay_loses_no_byte_under_loss():
    listener = socket.create_server(("127.0.0.1", 0))
    with listener, LinkRelay(listener.getsockname()[1], seed=2) as relay:
        relay.faults.loss = 0.3
        with socket.create_connection(("127.0.0.1", relay.port), timeout=5) as client:
            server, _ = listener.accept()
            with server:
                server.settimeout(10)
                payload = bytes(range(256)) * 400  # about 70 segments
                client.sendall(payload)
                got = bytearray()
                while len(got) < len(payload):
                    got += server.recv(65536)
    assert bytes(got) == payload


def test_a_lost_tcp_segment_costs_the_minimum_rto_and_a_round_trip():
    assert Faults().retransmit_s() == pytest.approx(0.2)
    assert Faults(delay_s=0.05).retransmit_s() == pytest.approx(0.3)
