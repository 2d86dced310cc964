"""BebopClient against the fake Bebop on loopback: handshake, events, acks, PCMD, video."""

from __future__ import annotations

import time

import numpy as np
import pytest

from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk import frames as fr
from services.bebop_bridge.arsdk.client import BebopClient, ClientConfig, Connected
from services.bebop_bridge.video import VideoReceiver
from services.fake_bebop import FakeBebop, FakeConfig

pytestmark = pytest.mark.integration


def client_for(fake: FakeBebop, **kw) -> BebopClient:
    return BebopClient(ClientConfig(host="127.0.0.1", discovery_port=fake.discovery_port, **kw))


def wait_until(predicate, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_handshake_all_states_and_typed_events():
    with FakeBebop(FakeConfig(video=False, render=False)) as fake, client_for(fake) as client:
        assert isinstance(client.get_event(1.0), Connected)
        assert client.request_all_states().wait(2.0)
        assert client.wait_all_states(2.0)
        state = client.state
        assert state.connected and state.flying_state is cmds.FlyingState.LANDED
        assert state.battery_percent == 100 and state.altitude_m == 0.0

        assert client.takeoff().wait(2.0)
        assert wait_until(lambda: (client.state.altitude_m or 0) > 0.3)
        kinds = set()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            ev = client.get_event(0.2)
            if ev is not None:
                kinds.add(type(ev))
        # ~5 Hz telemetry arrives as typed messages.
        assert {cmds.AltitudeEvent, cmds.AttitudeEvent, cmds.SpeedEvent} <= kinds
        assert client.state.flying_state in (cmds.FlyingState.TAKINGOFF, cmds.FlyingState.HOVERING)
        time.sleep(1.5)
        stamped = client.drain_events()
        stamps = [e.stamp_ns for e in stamped]
        assert stamps == sorted(stamps) and stamps[-1] <= time.monotonic_ns()
        altitude_ns = [e.stamp_ns for e in stamped if isinstance(e.event, cmds.AltitudeEvent)]
        # 5 Hz on the wall clock: a wide margin, the fake's loop shares a loaded machine.
        gap_ms = float(np.median(np.diff(altitude_ns))) / 1e6
        assert len(altitude_ns) >= 4 and 100 < gap_ms < 500, (len(altitude_ns), gap_ms)

        assert client.set_max_tilt(20.0).wait(2.0)
        assert client.set_max_vertical_speed(1.5).wait(2.0)
        assert client.set_max_rotation_speed(90.0).wait(2.0)
        assert client.flat_trim().wait(2.0)
        assert client.camera_down().wait(2.0)
        lim = fake.vehicle.limits()
        assert np.degrees(lim.max_tilt_rad) == pytest.approx(20.0)
        assert lim.max_vertical_speed_mps == pytest.approx(1.5)
        assert np.degrees(lim.max_yaw_rate_radps) == pytest.approx(90.0)
        assert client.land().wait(2.0)
        assert wait_until(lambda: client.state.flying_state is cmds.FlyingState.LANDING, 2.0)
        assert client.stats().pongs_tx >= 1  # the fake pings every second
        assert fake.counters["pongs_rx"] >= 1


def test_lost_commands_and_lost_acks_are_retransmitted_and_executed_once():
    dropped = {"cmd": 0, "ack": 0}

    def drop_c2d(frame: fr.Frame) -> bool:
        # Lose the first two copies of every acknowledged command.
        acked_cmd = frame.type is fr.FrameType.DATA_WITH_ACK and frame.buffer_id == fr.C2D_ACK
        if acked_cmd and dropped["cmd"] < 2:
            dropped["cmd"] += 1
            return True
        return False

    def drop_d2c(frame: fr.Frame) -> bool:
        # Then lose the fake's first ack: the client resends, the fake must dedupe.
        ack = frame.type is fr.FrameType.ACK and frame.buffer_id == fr.ack_buffer_id(fr.C2D_ACK)
        if ack and dropped["ack"] < 1:
            dropped["ack"] += 1
            return True
        return False

    cfg = FakeConfig(video=False, render=False)
    with (
        FakeBebop(cfg, drop_c2d=drop_c2d, drop_d2c=drop_d2c) as fake,
        client_for(fake, ack_timeout_s=0.1) as client,
    ):
        delivery = client.takeoff()
        assert delivery.wait(3.0)
        assert delivery.retries == 3  # 2 lost on the way out, 1 whose ack was lost
        assert client.stats().retransmits == 3
        # The fake acks on receipt, then executes: give it that moment.
        assert wait_until(lambda: fake.counters["duplicates"] == 1, 1.0)
        assert wait_until(lambda: cmds.TAKE_OFF.name in fake.commands, 1.0)
        assert list(fake.commands).count(cmds.TAKE_OFF.name) == 1
        assert wait_until(lambda: client.state.flying_state is not cmds.FlyingState.LANDED)


def test_retries_are_bounded_when_the_drone_never_acks():
    def drop_all_acked(frame: fr.Frame) -> bool:
        return frame.type is fr.FrameType.DATA_WITH_ACK

    cfg = FakeConfig(video=False, render=False)
    with (
        FakeBebop(cfg, drop_c2d=drop_all_acked) as fake,
        client_for(fake, ack_timeout_s=0.05, max_retries=3) as client,
    ):
        delivery = client.land()
        assert not delivery.wait(2.0)
        assert delivery.done and delivery.retries == 3
        stats = client.stats()
        assert stats.retransmits == 3 and stats.commands_failed == 1
        assert client.connected  # PCMD/telemetry still flow: the link is up
        assert fake.counters["dropped_c2d"] == 4


def test_pcmd_rate_is_20hz_within_10_percent_over_10s():
    cfg = FakeConfig(video=False, render=False)
    with FakeBebop(cfg) as fake, client_for(fake) as client:
        for _ in range(5):  # settle, refreshing well within pcmd_max_age_s
            client.set_pcmd(1, 0, 10, 0, 0)
            time.sleep(0.1)
        start = len(fake.pcmds)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10.0:
            client.set_pcmd(1, 0, 10, 0, 0)  # the bridge refreshes it as it runs
            time.sleep(0.1)
        received = list(fake.pcmds)[start:]
        stats = client.stats()
    times = np.array([p.t_s for p in received])
    rate_hz = (len(times) - 1) / (times[-1] - times[0])
    gaps_ms = np.diff(times) * 1e3
    print(
        f"PCMD rate {rate_hz:.2f} Hz over {times[-1] - times[0]:.1f} s, "
        f"gap median {np.median(gaps_ms):.1f} ms p95 {np.percentile(gaps_ms, 95):.1f} ms"
    )
    assert 18.0 <= rate_hz <= 22.0
    odd = [p for p in received if (p.flag, p.pitch) != (1, 10)]
    assert not odd, (odd[:5], len(odd), stats)


def test_stale_pcmd_reverts_to_hover():
    cfg = FakeConfig(video=False, render=False)
    with FakeBebop(cfg) as fake, client_for(fake, pcmd_max_age_s=0.3) as client:
        assert client.set_pcmd(1, 5, 5, 5, 5)
        time.sleep(0.2)
        assert fake.pcmds[-1].flag == 1
        time.sleep(0.6)  # no fresh command: the sender falls back to hover
        last = fake.pcmds[-1]
        assert (last.flag, last.roll, last.pitch, last.yaw, last.gaz) == (0, 0, 0, 0, 0)


def test_bad_and_truncated_udp_frames_are_ignored_and_counted():
    cfg = FakeConfig(video=False, render=False)
    with FakeBebop(cfg) as fake, client_for(fake) as client:
        assert client.request_all_states().wait(2.0)
        time.sleep(0.3)  # let the fake's own first battery report pass
        good = fr.Frame(
            fr.FrameType.DATA, fr.D2C_NONACK, 200, cmds.encode(cmds.BATTERY_STATE_CHANGED, 42)
        )
        garbage = [
            b"",
            b"\x02\x7f",
            bytes.fromhex("02 7f 00 ff000000 01"),
            bytes.fromhex("09 7f 00 07000000"),
            good.encode() + b"\x04\x7e",  # good frame then a truncated one
            fr.Frame(fr.FrameType.DATA, fr.D2C_NONACK, 201, b"\x01\x04\x08\x00\x00").encode(),
        ]
        before = client.stats()
        for g in garbage:
            fake.inject(g)
        assert wait_until(lambda: client.stats().datagrams_bad - before.datagrams_bad >= 4, 2.0)
        assert wait_until(lambda: client.state.battery_percent == 42, 2.0)
        assert wait_until(lambda: client.stats().payloads_unknown > before.payloads_unknown, 2.0)
        after = client.stats()
        # b"" may not even be delivered as a datagram; the four malformed ones are counted.
        assert 4 <= after.datagrams_bad - before.datagrams_bad <= 5
        assert after.payloads_unknown - before.payloads_unknown == 1  # truncated altitude
        assert client.connected and client.request_all_states().wait(2.0)
        # And the drone side counts garbage it receives the same way.
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"\x04\x0b", ("127.0.0.1", fake.c2d_port))
        assert wait_until(lambda: fake.counters["datagrams_bad"] >= 1, 2.0)


def test_video_from_the_fake_decodes_every_frame_sent_856x480_with_latency_printed():
    with (
        FakeBebop(FakeConfig()) as fake,
        VideoReceiver(0) as video,
        client_for(fake, video_stream_port=video.port) as client,
    ):
        assert client.video_enable(True).wait(2.0)
        assert client.takeoff().wait(2.0)
        first = video.get_frame(3.0)  # first IDR arrived
        assert first is not None
        n0, t0 = video.frames_decoded, time.monotonic()
        latencies_ms, shapes, last = [], set(), first
        while time.monotonic() - t0 < 3.0:
            frame = video.get_frame(0.5)
            if frame is not None:
                latencies_ms.append(frame.latency_ns / 1e6)
                shapes.add(frame.image.shape)
                last = frame
        fps = (video.frames_decoded - n0) / (time.monotonic() - t0)
        lat = np.array(latencies_ms)
        print(
            f"video {fps:.1f} fps, arrival->decoded median {np.median(lat):.2f} ms "
            f"p95 {np.percentile(lat, 95):.2f} ms, {video.depacketizer.stats}"
        )
        assert shapes == {(480, 856)}
        # The rate is the fake's (it renders and encodes in real time, 30 fps nominal, fewer
        # on a loaded machine): what the receiver must do is decode every frame sent.
        sent = fake.counters["video_frames"]
        deadline = time.monotonic() + 3.0
        while video.frames_decoded < sent and time.monotonic() < deadline:
            time.sleep(0.05)  # the last frames sent are still on their way
        assert video.frames_decoded >= sent, (video.frames_decoded, sent, f"{fps:.1f} fps")
        assert video.depacketizer.stats.lost_packets == 0
        # The rendered view changes as the drone climbs: it is the camera, not a still.
        change = np.abs(last.image.astype(int) - first.image.astype(int)).mean()
        assert change > 5.0
        assert fake.video_enabled and fake.counters["video_frames"] > 60
