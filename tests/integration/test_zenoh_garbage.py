"""A service that receives garbage on its key logs it, counts it and keeps serving."""

from __future__ import annotations

import math
import re

import msgpack
import pytest

from schemas import VelocityCommand, encode
from services.common.echo import wait_echo_ready
from tests.integration.conftest import start_echo, wait_until

pytestmark = pytest.mark.integration


def _bad_payloads() -> list[bytes]:
    good = msgpack.unpackb(encode(VelocityCommand(1, 1, 0.1, 0.0, 0.0, 0.0)))
    wrong_version = dict(good, version=99)
    nan = dict(good, vx_mps=math.nan)
    return [
        b"\x00garbage\xff" * 3,
        msgpack.packb(wrong_version),
        msgpack.packb(nan),
        b"",
    ]


def test_garbage_is_counted_and_logged_and_valid_messages_still_flow(processes, router, open_node):
    vehicle = "garbage"
    echo = start_echo(processes, router, vehicle, "--status-period-s", "0.2")
    node = open_node("tester", vehicle)
    wait_echo_ready(node, vehicle)
    replies = node.subscribe("cmd/velocity", VelocityCommand, vehicle=f"{vehicle}-echo", depth=16)
    pub = node.publisher("cmd/velocity", VelocityCommand)
    bad = _bad_payloads()

    for payload in bad:
        pub.put_raw(payload)
    valid = VelocityCommand(
        stamp_ns=5, seq=7, vx_mps=0.2, vy_mps=0.0, vz_mps=-0.1, yaw_rate_radps=0.0
    )
    pub.put(valid)

    assert replies.recv(timeout_s=5.0) == valid  # the garbage did not stop the service
    assert replies.try_recv() is None  # and none of it was echoed
    # The periodic status line reports the count per key.
    pattern = re.compile(r"rx cmd/velocity=\d+ dropped=0 undecodable=(\d+)")
    assert wait_until(lambda: any(int(n) == len(bad) for n in pattern.findall(echo.log())), 5.0), (
        echo.log()
    )
    assert echo.terminate() == 0
    log = echo.log()
    # The first failure is logged with the field the codec blames; the flood is rate-limited.
    assert "dropped undecodable message on helipad/garbage/cmd/velocity" in log
    assert log.count("dropped undecodable message") < len(bad)
