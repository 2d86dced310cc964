"""A router process and two clients exchange every message type through the codec."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from schemas import CameraImage
from schemas.keys import KEYS
from services.common.echo import wait_echo_ready
from tests.integration.conftest import sample_messages, start_echo, wait_until

pytestmark = pytest.mark.integration


def test_every_message_type_crosses_the_router_to_another_process_and_back(
    processes, router, open_node
):
    vehicle = "xchg"
    echo = start_echo(processes, router, vehicle)
    node = open_node("tester", vehicle)
    wait_echo_ready(node, vehicle)
    samples = sample_messages()
    replies = {
        spec.name: node.subscribe(spec.name, spec.msg_type, vehicle=f"{vehicle}-echo", depth=4)
        for spec in KEYS
    }

    for spec in KEYS:
        node.publisher(spec.name, spec.msg_type).put(samples[spec.msg_type])

    for spec in KEYS:
        got = replies[spec.name].recv(timeout_s=5.0)
        assert got == samples[spec.msg_type], f"{spec.name}: echo differs or missing"
        assert type(got) is spec.msg_type
    assert node.totals().undecodable == 0
    assert echo.terminate() == 0


def test_latest_value_subscription_keeps_only_the_newest_frame(processes, router, open_node):
    vehicle = "latest"
    start_echo(processes, router, vehicle)
    node = open_node("tester", vehicle)
    wait_echo_ready(node, vehicle)
    frames = node.subscribe("camera/image", CameraImage, vehicle=f"{vehicle}-echo")  # depth 1
    base = sample_messages()[CameraImage]
    assert isinstance(base, CameraImage)
    pub = node.publisher("camera/image", CameraImage)
    for seq in range(10):
        pub.put(replace(base, seq=seq))

    # Let them arrive unread (Zenoh may drop some under load: congestion control "drop").
    assert wait_until(lambda: frames.counters.received >= 2, 5.0)
    settled = _settle(lambda: frames.counters.received)
    got = frames.recv(timeout_s=1.0)
    assert got is not None and got.seq >= settled - 1  # the newest arrival, not the first
    assert frames.try_recv() is None  # and nothing queued behind it
    assert frames.counters.dropped == settled - 1


def _settle(read, quiet_s: float = 0.3, timeout_s: float = 5.0) -> int:
    """Wait until ``read()`` stops changing for ``quiet_s``; return its value."""
    deadline = time.monotonic() + timeout_s
    value, since = read(), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.02)
        now_value = read()
        if now_value != value:
            value, since = now_value, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            break
    return value
