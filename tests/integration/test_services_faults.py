"""Faults during a real multi-process landing: a controller killed, garbage on every input."""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from pathlib import Path

import msgpack
import pytest

from schemas import encode
from schemas.keys import spec_for
from services.launch import (
    SERVICES,
    Observer,
    RunOptions,
    client_node,
    one_machine,
    wait_alive,
)
from tests.integration.conftest import sample_messages

#: The keys each service reads.
INPUTS = {
    "bebop_bridge": (
        "cmd/velocity",
        "cmd/land",
        "cmd/takeoff",
        "cmd/hover",
        "cmd/resume",
        "cmd/emergency",
    ),
    "tracker": ("camera/image", "detection"),
    "detector": ("camera/search",),
    "ibvs": ("camera/info", "state", "altitude", "track"),
}


def _bad_payloads(name: str) -> list[bytes]:
    """Random bytes, a wrong version, and a NaN (or, with no float field, a wrong type)."""
    msg_type = spec_for(name).msg_type
    wire = msgpack.unpackb(encode(sample_messages()[msg_type]), raw=False)
    wrong_version = dict(wire, version=99)
    floats = [k for k, v in wire.items() if isinstance(v, float)]
    poisoned = dict(wire, **({floats[0]: math.nan} if floats else {"seq": "x"}))
    return [b"\x93\x01garbage", msgpack.packb(wrong_version), msgpack.packb(poisoned)]


@pytest.mark.timeout(150)
def test_garbage_on_every_input_key_is_counted_and_the_landing_completes(tmp_path: Path) -> None:
    opts = RunOptions(seed=4, stats_file=str(tmp_path / "stats.json"))
    with (
        one_machine(opts, tmp_path / "logs") as (stack, endpoint),
        client_node(endpoint, "observer", opts.vehicle) as node,
        client_node(endpoint, "vandal", opts.vehicle) as vandal,
    ):
        observer = Observer(node)
        pubs = {n: vandal.publisher(n) for keys in INPUTS.values() for n in keys}
        bad = {n: _bad_payloads(n) for n in pubs}
        wait_alive(node, SERVICES, stack)
        stop = threading.Event()

        def flood() -> None:
            while not stop.wait(0.25):
                for name, pub in pubs.items():
                    for payload in bad[name]:
                        pub.put_raw(payload)

        thread = threading.Thread(target=flood, daemon=True)
        thread.start()
        try:
            observer.take_off(stack)
            landed = observer.until_landed(stack, 60)
        finally:
            stop.set()
            thread.join(2)
        stack.stop()
        logs = {name: stack.find(name).log() for name in INPUTS}
    assert landed, "the landing did not complete under garbage"
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert set(stats["undecodable"]) == set(INPUTS["bebop_bridge"])
    assert min(stats["undecodable"].values()) >= 3
    assert stats["commands_rejected"] == 0  # garbage never reached the safety gate
    for service, keys in INPUTS.items():
        for key in keys:
            assert f"undecodable message on helipad/{opts.vehicle}/{key}" in logs[service], (
                f"{service} did not log garbage on {key}"
            )


@pytest.mark.timeout(120)
def test_bridge_hovers_within_300_ms_when_the_ibvs_process_dies(tmp_path: Path) -> None:
    opts = RunOptions(seed=0, stats_file=str(tmp_path / "stats.json"))
    with (
        one_machine(opts, tmp_path / "logs") as (stack, endpoint),
        client_node(endpoint, "observer", opts.vehicle) as node,
    ):
        observer = Observer(node)
        states = node.subscribe("state", depth=64)
        wait_alive(node, SERVICES, stack)
        observer.take_off(stack)
        deadline = time.monotonic() + 60
        flying_tracked = 0
        while time.monotonic() < deadline and flying_tracked < 15:
            node.wait(0.05)
            obs = observer.poll()
            track = observer.last_track
            if obs.last_state == "flying" and track is not None and track.status == "tracking":
                flying_tracked += 1
        assert flying_tracked >= 15, "never servoing in flight"
        states.drain()
        ibvs = stack.find("ibvs").popen
        ibvs.send_signal(signal.SIGKILL)
        killed_at = time.monotonic()
        hovered_at = None
        while time.monotonic() < killed_at + 3 and hovered_at is None:
            state = states.recv(timeout_s=0.05)
            if state is not None and state.flying_state == "hovering":
                hovered_at = time.monotonic()
        ibvs.wait(5)
    assert hovered_at is not None, "the bridge never hovered after the ibvs died"
    # 300 ms is the watchdog; the liveliness DELETE is usually faster. The margin covers
    # the state message's own trip to this process.
    assert hovered_at - killed_at < 0.3 + 0.1, f"hovered after {hovered_at - killed_at:.3f} s"
