"""``FakeBebop``: the drone side of ARSDK3 on loopback, flying the simulator.

Threads (all stop on ``close()``):

* discovery: the JSON handshake on the discovery port (``DiscoveryServer``);
* rx: c2d frames on the UDP port it gave in the handshake, acks
  DATA_WITH_ACK (dropping the duplicates a lost ack causes), pongs, commands;
* flight: steps the simulator at ``physics_hz`` and sends telemetry at the
  real drone's rates: Altitude/Attitude/Speed at ~5 Hz on the non-ack
  buffer, FlyingState on change on the ack buffer, Battery on change, a ping
  every second; hovers the drone when the controller goes silent;
* video: renders the nadir camera at 30 fps, H.264 (libx264 ultrafast,
  zerolatency), RTP to the controller's stream port, once VideoEnable(1);
* Wi-Fi (only when ``video_link`` or ``command_link`` is not ideal): the links of
  ``helipad.sim.video`` decide when each frame's packets leave (capture + latency with
  jitter, never before encoded) and which frames are lost in bursts (not encoded, so
  the stream stays decodable: no codec artefacts), and when each PCMD reaches the
  vehicle (or is lost); ``DelayLine`` carries them out. The RTP timestamp stays the
  capture time;
* RTCP, on the control port it gives in the handshake (``arstream2_server_control_port``),
  as ARStream2 does: a sender report every ``SR_PERIOD_S`` while streaming (the RTP
  timestamp of that instant and the drone's clock) and an immediate answer to each
  clock-delta packet of the controller, so the controller can stamp frames with their
  capture time on its own clock (``services.bebop_bridge.rtcp``).

The drone's clock (its RTP timestamps, sender reports, clock-delta times) is the fake's
clock plus ``clock_offset_s``, so tests can prove the controller's mapping across clocks
that differ; ``captures`` keeps each frame's RTP timestamp and its capture on the fake's
clock (the truth those tests compare the controller's stamps with).

Fault hooks for tests: ``drop_c2d(frame)`` / ``drop_d2c(frame)`` return True
to lose a frame; ``inject(datagram)`` sends raw bytes to the controller.
"""

from __future__ import annotations

import contextlib
import logging
import math
import random
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from helipad.sim.video import VideoLink, VideoLinkParams
from services.bebop_bridge import rtcp
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk import frames as fr
from services.bebop_bridge.arsdk.discovery import DiscoveryServer
from services.bebop_bridge.pacing import FixedRate
from services.bebop_bridge.video import RTP_CLOCK_HZ, recv_datagram, stream_video
from services.fake_bebop.drone import Scene, SimulatedBebop
from services.fake_bebop.wifi import DelayLine

log = logging.getLogger(__name__)

FrameFilter = Callable[[fr.Frame], bool]
#: Sender reports, seconds apart while streaming (ARStream2 sends them about as often).
SR_PERIOD_S = 0.5
#: Most ``captures`` kept (a minute at 30 fps).
CAPTURES_KEPT = 1800


@dataclass(frozen=True)
class FakeConfig:
    """What the fake listens on and how fast it talks.

    Attributes
    ----------
    host : str
        Address to bind (loopback by default).
    discovery_port : int
        TCP port of the handshake; 0 picks a free one (read ``FakeBebop.discovery_port``).
    telemetry_hz : float
        Altitude/Attitude/Speed rate (the Bebop 2 sends them at ~5 Hz).
    physics_hz : float
        Simulator step rate.
    fps : int
        Video frame rate (the Bebop 2 streams 30 fps).
    render : bool
        Render the pad scene; False streams a cheap test pattern.
    video : bool
        Stream video at all once enabled.
    link_timeout_s : float
        Controller silent this long -> hover, as the drone does.
    ack_timeout_s, max_retries : float, int
        Retransmission of the fake's own acknowledged events.
    video_link, command_link : VideoLinkParams
        The Wi-Fi of the video (capture to the packets leaving) and of the PCMDs (their
        arrival to the vehicle flying them); ideal by default.
    clock_offset_s : float
        The drone's clock minus the fake's, seconds, in [0, 1e6] (module docstring).
    rtcp : bool
        Speak RTCP on the control port; False: a drone that sends none.
    """

    host: str = "127.0.0.1"
    discovery_port: int = 0
    telemetry_hz: float = 5.0
    physics_hz: float = 50.0
    fps: int = 30
    render: bool = True
    video: bool = True
    link_timeout_s: float = 1.0
    ack_timeout_s: float = 0.15
    max_retries: int = 5
    scene: Scene = field(default_factory=Scene)
    video_link: VideoLinkParams = field(default_factory=VideoLinkParams)
    command_link: VideoLinkParams = field(default_factory=VideoLinkParams)
    clock_offset_s: float = 0.0
    rtcp: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clock_offset_s) and 0 <= self.clock_offset_s <= 1e6):
            raise ValueError(f"clock_offset_s: must be in [0, 1e6], got {self.clock_offset_s}")


@dataclass(frozen=True)
class Capture:
    """One frame sent: its RTP timestamp and its capture on the fake's clock (seconds)."""

    rtp_timestamp: int
    t_s: float


@dataclass(frozen=True)
class ReceivedPcmd:
    """A PCMD as the fake received it (``t_s`` from the fake's clock)."""

    t_s: float
    flag: int
    roll: int
    pitch: int
    yaw: int
    gaz: int
    session: int


class FakeBebop:
    """A Bebop 2 on loopback. Use as a context manager or call ``close()``."""

    def __init__(
        self,
        config: FakeConfig | None = None,
        *,
        drop_c2d: FrameFilter | None = None,
        drop_d2c: FrameFilter | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = cfg = config or FakeConfig()
        self.drop_c2d = drop_c2d
        self.drop_d2c = drop_d2c
        self._clock = clock
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self.vehicle = SimulatedBebop(cfg.scene, render=cfg.render)
        self.pcmds: deque[ReceivedPcmd] = deque(maxlen=5000)
        self.commands: deque[str] = deque(maxlen=1000)
        self.counters: dict[str, int] = {
            "datagrams_bad": 0,
            "frames_rx": 0,
            "duplicates": 0,
            "acks_tx": 0,
            "dropped_c2d": 0,
            "dropped_d2c": 0,
            "pongs_rx": 0,
            "video_frames": 0,
            "video_packets": 0,
            "video_frames_lost": 0,
            "pcmds_lost": 0,
            "sessions": 0,
            "video_octets": 0,
            "rtcp_rx": 0,
            "rtcp_bad": 0,
            "sender_reports": 0,
            "clock_deltas_tx": 0,
        }
        self.captures: deque[Capture] = deque(maxlen=CAPTURES_KEPT)
        self._ssrc = random.Random(cfg.scene.seed).getrandbits(32)
        seed = cfg.scene.seed
        self._video_link = VideoLink(cfg.video_link, np.random.default_rng([seed, 0x71]))
        self._command_link = VideoLink(cfg.command_link, np.random.default_rng([seed, 0xC0]))
        self._wifi: DelayLine | None = None
        if not (cfg.video_link.ideal and cfg.command_link.ideal):
            self._wifi = DelayLine(clock)
        self._frame_leaves_s = 0.0  # when the packets of the frame being encoded leave
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((cfg.host, 0))
        self._udp.settimeout(0.1)
        self.c2d_port: int = self._udp.getsockname()[1]
        self._control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._control.bind((cfg.host, 0))
        self._control.settimeout(0.05)
        self.control_port: int = self._control.getsockname()[1]
        self._control_to: tuple[str, int] | None = None
        self._seqs = fr.SequenceCounters()
        self._seq_in = fr.SequenceFilter()
        self._acked = fr.AckQueue(self._send_filtered, cfg.ack_timeout_s, clock)
        self._controller: tuple[str, int] | None = None
        self._stream_to: tuple[str, int] | None = None
        self._video_on = False
        self._session = 0
        self._last_rx_s = 0.0
        self._discovery = DiscoveryServer(cfg.host, cfg.discovery_port, self._on_handshake)
        self.discovery_port: int = self._discovery.port
        self._threads = [
            threading.Thread(target=self._rx_loop, name="fake-rx", daemon=True),
            threading.Thread(target=self._flight_loop, name="fake-flight", daemon=True),
        ]
        if cfg.video:
            self._threads.append(
                threading.Thread(target=self._video_loop, name="fake-video", daemon=True)
            )
            if cfg.rtcp:
                self._threads.append(
                    threading.Thread(target=self._rtcp_loop, name="fake-rtcp", daemon=True)
                )
        for t in self._threads:
            t.start()

    # --- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        self._stop.set()
        self._discovery.close()
        for t in self._threads:
            t.join(timeout=3.0)
        if self._wifi is not None:
            self._wifi.close()
        self._acked.reset()
        self._udp.close()
        self._control.close()

    def __enter__(self) -> FakeBebop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> int:
        """How many handshakes were accepted."""
        return self._session

    @property
    def video_enabled(self) -> bool:
        return self._video_on

    def report(self) -> dict[str, Any]:
        """Where the drone is against the pad (its centre; yaw modulo 180°, the H's
        symmetry) and what the Wi-Fi lost: the fake's side of a landing."""
        from helipad.sim.closedloop import position_error_m, yaw_error_deg

        with self._lock:
            truth = self.vehicle.world.truth()
            state = self.vehicle.flying_state
        return {
            "flying_state": state.name.lower(),
            "pos_err_m": round(position_error_m(truth), 4),
            "yaw_err_deg": round(yaw_error_deg(truth, 0.0), 3),
            "video_latency_ms": round(self.config.video_link.latency_s * 1e3, 1),
            "video_frames": self.counters["video_frames"],
            "video_frames_lost": self.counters["video_frames_lost"],
            "clock_offset_s": self.config.clock_offset_s,
            "sender_reports": self.counters["sender_reports"],
            "clock_deltas_tx": self.counters["clock_deltas_tx"],
            "pcmds": self.vehicle.pcmd_received,
            "pcmds_lost": self.counters["pcmds_lost"],
        }

    # --- handshake ------------------------------------------------------------------------

    def _on_handshake(self, request: dict[str, Any], peer_host: str) -> dict[str, Any]:
        d2c = request["d2c_port"]
        if isinstance(d2c, bool) or not isinstance(d2c, int) or not 0 < d2c < 65536:
            raise ValueError(f"bad d2c_port {d2c!r}")
        stream = request.get("arstream2_client_stream_port")
        control = request.get("arstream2_client_control_port")
        with self._lock:
            self._controller = (peer_host, d2c)
            self._stream_to = (peer_host, stream) if isinstance(stream, int) else None
            self._control_to = (
                (peer_host, control)
                if isinstance(control, int)
                and not isinstance(control, bool)
                and 0 < control < 65536
                else None
            )
            self._seqs.reset()
            self._seq_in.reset()
            self._acked.reset()
            self._session += 1
            self.counters["sessions"] += 1
            self._last_rx_s = self._clock()
        log.info("controller %s connected (d2c %d)", peer_host, d2c)
        return {
            "status": 0,
            "c2d_port": self.c2d_port,
            "arstream_fragment_size": 65000,
            "arstream_fragment_maximum_number": 4,
            "arstream_max_ack_interval": 0,
            "arstream2_server_stream_port": 5004,
            "arstream2_server_control_port": self.control_port,
            "arstream2_max_packet_size": 1500,
            "arstream2_max_latency": 0,
            "arstream2_max_network_latency": 200,
            "arstream2_max_bitrate": 2500000,
            "arstream2_parameter_sets": "",
            "c2d_update_port": 51,
            "c2d_user_port": 21,
        }

    # --- sending --------------------------------------------------------------------------

    def _send_raw(self, datagram: bytes) -> None:
        target = self._controller
        if target is None:
            return
        with contextlib.suppress(OSError):
            self._udp.sendto(datagram, target)

    def _send_filtered(self, datagram: bytes) -> None:
        for frame in fr.decode_datagram(datagram).frames:
            self._send_frame(frame)

    def _send_frame(self, frame: fr.Frame) -> None:
        if self.drop_d2c is not None and self.drop_d2c(frame):
            self.counters["dropped_d2c"] += 1
            return
        self._send_raw(frame.encode())

    def _send_event(self, payload: bytes, *, acked: bool = False) -> None:
        if acked:
            self._acked.submit(
                fr.D2C_ACK, payload, max_retries=self.config.max_retries, name="event"
            )
            return
        with self._lock:
            seq = self._seqs.next(fr.D2C_NONACK)
        self._send_frame(fr.Frame(fr.FrameType.DATA, fr.D2C_NONACK, seq, payload))

    def inject(self, datagram: bytes) -> None:
        """Send raw bytes to the controller (for malformed-input tests)."""
        self._send_raw(datagram)

    # --- receiving --------------------------------------------------------------------------

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            # None: a timeout, or e.g. ECONNREFUSED after sending to a controller that left.
            data = recv_datagram(self._udp, 65535)
            if data is None:
                continue
            decoded = fr.decode_datagram(data)
            self.counters["datagrams_bad"] += decoded.bad
            for frame in decoded.frames:
                if self.drop_c2d is not None and self.drop_c2d(frame):
                    self.counters["dropped_c2d"] += 1
                    continue
                self.counters["frames_rx"] += 1
                self._last_rx_s = self._clock()
                self._handle(frame)

    def _handle(self, frame: fr.Frame) -> None:
        if frame.type is fr.FrameType.ACK:
            self._acked.on_ack(frame)
            return
        if frame.type is fr.FrameType.DATA_WITH_ACK:
            self._send_frame(fr.make_ack(frame))
            self.counters["acks_tx"] += 1
        if frame.buffer_id == fr.PONG_BUFFER:
            self.counters["pongs_rx"] += 1
            return
        if frame.buffer_id == fr.PING_BUFFER:
            with self._lock:
                seq = self._seqs.next(fr.PONG_BUFFER)
            self._send_frame(fr.Frame(fr.FrameType.DATA, fr.PONG_BUFFER, seq, frame.payload))
            return
        with self._lock:
            if not self._seq_in.accept(frame):
                self.counters["duplicates"] += 1
                return
        decoded = cmds.decode(frame.payload)
        if decoded:
            self._execute(decoded)

    def _execute(self, decoded: cmds.Decoded) -> None:
        key, a = decoded.cmd.key if decoded.cmd else (-1, -1, -1), decoded.args
        self.commands.append(decoded.name)
        v = self.vehicle
        with self._lock:
            if key == cmds.PCMD.key:
                self._pcmd_over_wifi(a)
            elif key == cmds.TAKE_OFF.key:
                v.takeoff()
            elif key == cmds.LANDING.key:
                v.land()
            elif key == cmds.EMERGENCY.key:
                v.emergency()
            elif key == cmds.FLAT_TRIM.key:
                self._send_event(cmds.encode(cmds.FLAT_TRIM_CHANGED), acked=True)
            elif key == cmds.MAX_TILT.key:
                v.set_limits(max_tilt_deg=a["current"])
                self._send_settings()
            elif key == cmds.MAX_VERTICAL_SPEED.key:
                v.set_limits(max_vertical_speed_mps=a["current"])
                self._send_settings()
            elif key == cmds.MAX_ROTATION_SPEED.key:
                v.set_limits(max_rotation_speed_dps=a["current"])
                self._send_settings()
            elif key == cmds.VIDEO_ENABLE.key:
                self._video_on = bool(a["enable"])
                state = cmds.VideoState.ENABLED if self._video_on else cmds.VideoState.DISABLED
                self._send_event(cmds.encode(cmds.VIDEO_ENABLE_CHANGED, int(state)), acked=True)
            elif key == cmds.CAMERA_ORIENTATION_V2.key:
                # The Bebop 2's digital camera tilts within [-90, 90] degrees.
                tilt = max(-90.0, min(90.0, a["tilt"]))
                self._send_event(cmds.encode(cmds.CAMERA_ORIENTATION_V2_CHANGED, tilt, a["pan"]))
            elif key == cmds.ALL_STATES.key:
                self._send_all_states()
            elif key == cmds.ALL_SETTINGS.key:
                self._send_settings()
                self._send_event(cmds.encode(cmds.ALL_SETTINGS_CHANGED), acked=True)

    def _pcmd_over_wifi(self, a: dict[str, Any]) -> None:
        """A PCMD crosses the command link: flown at its arrival, or lost."""
        arrive_ns = self._command_link.deliver(round(self._clock() * 1e9))
        if arrive_ns is None:
            self.counters["pcmds_lost"] += 1
        elif self._wifi is None or self.config.command_link.ideal:
            self._fly_pcmd(a)
        else:
            self._wifi.put(arrive_ns * 1e-9, lambda: self._fly_pcmd(a))

    def _fly_pcmd(self, a: dict[str, Any]) -> None:
        with self._lock:
            self.pcmds.append(
                ReceivedPcmd(
                    self._clock(),
                    a["flag"],
                    a["roll"],
                    a["pitch"],
                    a["yaw"],
                    a["gaz"],
                    self._session,
                )
            )
            self.vehicle.pcmd(a["flag"], a["roll"], a["pitch"], a["yaw"], a["gaz"])

    def _send_settings(self) -> None:
        lim = self.vehicle.limits()
        self._send_event(
            cmds.encode(cmds.MAX_TILT_CHANGED, math.degrees(lim.max_tilt_rad), 5.0, 35.0),
            acked=True,
        )
        self._send_event(
            cmds.encode(cmds.MAX_VERTICAL_SPEED_CHANGED, lim.max_vertical_speed_mps, 0.5, 6.0),
            acked=True,
        )
        self._send_event(
            cmds.encode(
                cmds.MAX_ROTATION_SPEED_CHANGED, math.degrees(lim.max_yaw_rate_radps), 10.0, 200.0
            ),
            acked=True,
        )

    def _send_all_states(self) -> None:
        t = self.vehicle.telemetry()
        self._send_event(cmds.encode(cmds.FLYING_STATE_CHANGED, int(t.flying_state)), acked=True)
        self._send_event(cmds.encode(cmds.BATTERY_STATE_CHANGED, t.battery_percent))
        self._send_telemetry(t)
        self._send_event(cmds.encode(cmds.ALL_STATES_CHANGED), acked=True)

    def _send_telemetry(self, t: Any) -> None:
        self._send_event(cmds.encode(cmds.ALTITUDE_CHANGED, t.altitude_m))
        self._send_event(cmds.encode(cmds.ATTITUDE_CHANGED, t.roll_rad, t.pitch_rad, t.yaw_rad))
        self._send_event(cmds.encode(cmds.SPEED_CHANGED, t.north_mps, t.east_mps, t.down_mps))

    # --- flight ---------------------------------------------------------------------------

    def _flight_loop(self) -> None:
        cfg = self.config
        dt = 1.0 / cfg.physics_hz
        telemetry_every = max(1, round(cfg.physics_hz / cfg.telemetry_hz))
        ping_every = max(1, round(cfg.physics_hz))
        last_state: cmds.FlyingState | None = None
        last_battery: int | None = None
        schedule, step = FixedRate(dt, self._clock()), 0
        while not self._stop.is_set():
            now = self._clock()
            with self._lock:
                connected = self._controller is not None
                if connected and now - self._last_rx_s > cfg.link_timeout_s:
                    self.vehicle.hover()  # the Bebop hovers when PCMD stops
                self.vehicle.step(dt)
                t = self.vehicle.telemetry()
            if connected:
                if t.flying_state != last_state:
                    payload = cmds.encode(cmds.FLYING_STATE_CHANGED, int(t.flying_state))
                    self._send_event(payload, acked=True)
                    last_state = t.flying_state
                if t.battery_percent != last_battery:
                    self._send_event(cmds.encode(cmds.BATTERY_STATE_CHANGED, t.battery_percent))
                    last_battery = t.battery_percent
                if step % telemetry_every == 0:
                    self._send_telemetry(t)
                if step % ping_every == 0:
                    self._ping(now)
                self._acked.poll(now)
            step += 1
            schedule.advance(now)
            self._stop.wait(max(0.0, schedule.next_s - self._clock()))

    def _ping(self, now_s: float) -> None:
        # libARNetwork pings carry a timespec (tv_sec, tv_nsec) the peer echoes back.
        sec = int(now_s)
        payload = struct.pack("<qq", sec, int((now_s - sec) * 1e9))
        with self._lock:
            seq = self._seqs.next(fr.PING_BUFFER)
        self._send_frame(fr.Frame(fr.FrameType.DATA, fr.PING_BUFFER, seq, payload))

    # --- video ----------------------------------------------------------------------------

    def _video_loop(self) -> None:
        cam = self.vehicle.camera

        def grab(index: int) -> tuple[NDArray[np.uint8], float] | None:
            if not self._video_on or self._stream_to is None:
                return None
            with self._lock:
                t_s = self._clock()
                leaves_ns = self._video_link.deliver(round(t_s * 1e9))
                if leaves_ns is None:  # lost on the Wi-Fi: never encoded (module docstring)
                    self.counters["video_frames_lost"] += 1
                    return None
                self._frame_leaves_s = leaves_ns * 1e-9
                drone_s = t_s + self.config.clock_offset_s
                self.captures.append(Capture(int(drone_s * RTP_CLOCK_HZ) & 0xFFFFFFFF, t_s))
                return self.vehicle.camera_image(index), drone_s

        def send_now(packet: bytes) -> None:
            target = self._stream_to
            if target is not None:
                with contextlib.suppress(OSError):  # as UDP would
                    self._udp.sendto(packet, target)

        def send(packet: bytes) -> None:
            if self._wifi is None or self.config.video_link.ideal:
                send_now(packet)
            else:
                self._wifi.put(self._frame_leaves_s, lambda: send_now(packet))

        stream_video(
            grab,
            send,
            size_px=(cam.width_px, cam.height_px),
            fps=self.config.fps,
            ssrc=self._ssrc,
            stop=self._stop,
            clock=self._clock,
            counters=self.counters,
        )

    # --- RTCP -----------------------------------------------------------------------------

    def _drone_us(self) -> int:
        return round((self._clock() + self.config.clock_offset_s) * 1e6)

    def _send_rtcp(self, packet: bytes) -> None:
        target = self._control_to
        if target is not None:
            with contextlib.suppress(OSError):  # as UDP would
                self._control.sendto(packet, target)

    def _sender_report(self) -> bytes:
        now_us = self._drone_us()
        return rtcp.build_sr(
            rtcp.SenderReport(
                self._ssrc,
                now_us,
                int(now_us * RTP_CLOCK_HZ / 1e6) & 0xFFFFFFFF,
                self.counters["video_packets"],
                self.counters["video_octets"],
            )
        )

    def _rtcp_loop(self) -> None:
        next_sr_s = 0.0
        while not self._stop.is_set():
            now_s = self._clock()
            if self._video_on and now_s >= next_sr_s:
                self._send_rtcp(self._sender_report())
                self.counters["sender_reports"] += 1
                next_sr_s = now_s + SR_PERIOD_S
            data = recv_datagram(self._control, 2048)
            if data is None:
                continue
            rx_us = self._drone_us()
            try:
                packets = rtcp.parse_rtcp(data)
            except rtcp.RtcpError as exc:
                self.counters["rtcp_bad"] += 1
                log.debug("bad RTCP from the controller: %s", exc)
                continue
            self.counters["rtcp_rx"] += 1
            for p in packets:
                if isinstance(p, rtcp.ClockDelta):  # answered at once: echo its transmit time
                    answer = rtcp.ClockDelta(self._ssrc, p.transmit_us, rx_us, self._drone_us())
                    self._send_rtcp(rtcp.build_clock_delta(answer))
                    self.counters["clock_deltas_tx"] += 1
