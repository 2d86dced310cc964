"""The bridge with the bebop backend under faults, over a real router and real Zenoh.

The bridge (``services.bebop_bridge.service.Bridge`` with a real ``BebopBackend``) runs
in a thread of the test as a client of a router process; the fake Bebop is a process
(killed with SIGKILL) or in-process (restarted on the same port, garbage injected).
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from helipad.pcmd import Pcmd
from schemas import Altitude, TakeoffCommand, VehicleState, VelocityCommand
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk import frames as fr
from services.bebop_bridge.bebop import BebopBackend, BebopOptions
from services.bebop_bridge.service import Bridge, BridgeSettings
from services.common.procs import free_tcp_port
from services.common.runner import ZenohNode
from services.common.zenoh_config import build_config
from services.fake_bebop import FakeBebop, FakeConfig
from tests.integration.conftest import Processes, Router, start_fake_bebop, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
VEHICLE = "bebopfault"


@dataclass
class RunningBridge:
    bridge: Bridge
    backend: BebopBackend
    node: ZenohNode


@contextlib.contextmanager
def bridge_thread(router: Router, backend: BebopBackend) -> Iterator[RunningBridge]:
    """The bridge's loop in a thread, as a client of ``router``; stopped and joined at exit."""
    config = build_config(
        mode="client", connect=[router.endpoint], multicast_scouting=False, env={}
    )
    settings = BridgeSettings(vehicle=VEHICLE, backend="bebop", require_ibvs=False)
    with ZenohNode.open("bebop_bridge", VEHICLE, config) as node:
        bridge = Bridge(node, settings, backend)
        errors: list[BaseException] = []

        def run() -> None:
            try:
                bridge.run()
            except BaseException as exc:  # surfaced in the test below
                errors.append(exc)

        thread = threading.Thread(target=run, name="bridge", daemon=True)
        thread.start()
        try:
            yield RunningBridge(bridge, backend, node)
        finally:
            node.request_stop("test over")
            thread.join(10.0)
        assert not thread.is_alive(), "the bridge did not stop"
        assert not errors, f"the bridge failed: {errors!r}"


def backend_for(port: int) -> BebopBackend:
    opts = BebopOptions(
        ip="127.0.0.1",
        discovery_port=port,
        loss_timeout_s=0.8,
        reconnect_interval_s=0.2,
        handshake_timeout_s=1.0,
    )
    return BebopBackend(opts)


def latest(states: list[VehicleState], pred: Callable[[VehicleState], bool]) -> bool:
    return bool(states) and pred(states[-1])


def test_fake_killed_mid_flight_is_reported_then_reconnected_without_a_stale_command(
    processes: Processes, router: Router, open_node: Callable[..., ZenohNode]
) -> None:
    fake_proc, port = start_fake_bebop(processes, "--test-pattern")
    observer = open_node("tester", VEHICLE)
    states_sub = observer.subscribe("state", VehicleState, depth=256)
    takeoff = observer.publisher("cmd/takeoff", TakeoffCommand)
    velocity = observer.publisher("cmd/velocity", VelocityCommand)
    states: list[VehicleState] = []

    def drain() -> list[VehicleState]:
        states.extend(states_sub.drain())
        return states

    backend = backend_for(port)
    with bridge_thread(router, backend) as run:
        assert wait_until(lambda: latest(drain(), lambda s: s.connected), 10.0)
        assert states[-1].backend == "bebop"

        def take_off() -> bool:
            takeoff.put(TakeoffCommand(time.time_ns(), "test"))
            return latest(drain(), lambda s: s.flying_state == "hovering")

        assert wait_until(take_off, 10.0, 0.3)
        # Flying forward on fresh commands (stamps on the backend's clock, as frames are).
        seq = 0
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            velocity.put(VelocityCommand(backend.clock_ns(), seq, 0.5, 0.0, 0.0, 0.0))
            seq += 1
            time.sleep(1 / 30)
        client = backend.client
        assert client is not None and client.stats().pcmd_sent > 0

        fake_proc.popen.send_signal(signal.SIGKILL)
        fake_proc.popen.wait(5)
        # The loss is reported on `state`, and nothing more goes on the wire.
        assert wait_until(lambda: latest(drain(), lambda s: not s.connected), 5.0)
        sent = client.stats().pcmd_sent
        time.sleep(0.5)
        assert client.stats().pcmd_sent == sent
        assert backend.losses == 1 and run.bridge.stats()["commands_accepted"] >= 10

        # The drone comes back still in the air (it hovered on its own meanwhile).
        with FakeBebop(FakeConfig(discovery_port=port, render=False)) as fake:
            fake.vehicle.takeoff()
            assert wait_until(lambda: latest(drain(), lambda s: s.connected), 5.0)
            assert backend.reconnects == 1
            assert wait_until(lambda: latest(drain(), lambda s: s.flying_state == "hovering"), 5.0)
            time.sleep(0.5)
            before_new = list(fake.pcmds)
            assert len(before_new) >= 5
            # Nothing from before the loss reaches the drone: hover only.
            assert all(
                (p.flag, p.roll, p.pitch, p.yaw, p.gaz) == (0, 0, 0, 0, 0) for p in before_new
            )

            # A new command (from after the reconnection) is obeyed again, once a frame
            # from after it has arrived.
            def fresh_command_obeyed() -> bool:
                nonlocal seq
                velocity.put(VelocityCommand(backend.clock_ns(), seq, 0.5, 0.0, 0.0, 0.0))
                seq += 1
                return any(p.flag == 1 and p.pitch > 0 for p in fake.pcmds)

            assert wait_until(fresh_command_obeyed, 4.0, 1 / 30)
            assert not backend.holding_hover
            assert run.bridge.stats()["frames_published"] > 0


def test_bad_and_truncated_udp_frames_are_ignored_and_counted_by_the_running_bridge(
    router: Router, open_node: Callable[..., ZenohNode]
) -> None:
    observer = open_node("tester", VEHICLE)
    alt_sub = observer.subscribe("altitude", Altitude, depth=256)
    state_sub = observer.subscribe("state", VehicleState, depth=256)
    garbage = [
        b"\x02\x7f",  # shorter than a header
        bytes.fromhex("02 7f 00 ff000000 01"),  # size beyond the datagram
        bytes.fromhex("09 7f 00 07000000"),  # unknown frame type
        fr.Frame(
            fr.FrameType.DATA, fr.D2C_NONACK, 250, cmds.encode(cmds.BATTERY_STATE_CHANGED, 42)
        ).encode()
        + b"\x04\x7e",
    ]
    with FakeBebop(FakeConfig(render=False, video=False)) as fake:
        backend = backend_for(fake.discovery_port)
        with bridge_thread(router, backend):
            assert wait_until(lambda: bool(alt_sub.drain()), 10.0)
            client = backend.client
            assert client is not None
            before = client.stats()
            for _ in range(5):
                for g in garbage:
                    fake.inject(g)
                time.sleep(0.05)
            assert wait_until(
                lambda: client.stats().datagrams_bad - before.datagrams_bad >= 20, 3.0
            )
            # The good frame before the truncated tail still counts: battery 42 on `state`.
            assert wait_until(lambda: any(s.battery_pct == 42 for s in state_sub.drain()), 3.0)
            alt_sub.drain()
            assert wait_until(lambda: len(alt_sub.drain()) > 0, 2.0)  # still publishing
            after = client.stats()
            assert after.datagrams_bad - before.datagrams_bad == 20
            assert client.connected and after.losses == 0
            print(json.dumps({"datagrams_bad": after.datagrams_bad, "bad_bytes": after.bad_bytes}))


def test_after_a_reconnection_the_backend_hovers_until_a_frame_from_after_it_arrives() -> None:
    port = free_tcp_port()
    forward = Pcmd(1, 0, 30, 0, 0)
    fake = FakeBebop(FakeConfig(discovery_port=port, render=False))
    backend = backend_for(port)
    backend.start()
    try:
        fake.vehicle.takeoff()

        def flies_forward() -> bool:
            backend.poll()
            backend.send_pcmd(forward)
            return bool(fake.pcmds) and fake.pcmds[-1].pitch == 30

        assert wait_until(flies_forward, 5.0, 0.05)
        fake.close()  # the drone goes silent...
        assert wait_until(lambda: not backend.poll().connected, 3.0, 0.05)
        fake = FakeBebop(FakeConfig(discovery_port=port, render=False))  # ...and comes back
        fake.vehicle.takeoff()
        first_frame_s = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and first_frame_s is None:
            tel = backend.poll()
            if tel.connected and tel.frames:
                first_frame_s = time.monotonic()
            backend.send_pcmd(forward)  # the bridge keeps asking for the old command
            time.sleep(0.02)
        assert first_frame_s is not None and backend.reconnects == 1
        # The bridge asked for the old command all along; none of it reached the drone
        # before a fresh frame: it was refused while disconnected, held (sent as hover)
        # once connected. How many of each depends on when the first frame came.
        before_frame = [p for p in fake.pcmds if p.t_s < first_frame_s]
        assert backend.pcmd_held + backend.pcmd_refused > 0
        assert all((p.flag, p.pitch) == (0, 0) for p in before_frame)
        assert wait_until(flies_forward, 2.0, 0.02)
    finally:
        backend.stop()
        fake.close()
