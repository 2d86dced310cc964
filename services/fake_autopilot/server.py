"""``FakeAutopilot``: a MAVLink 2 vehicle (PX4 semantics) flying the simulator, on loopback.

Threads (all stop on ``close()``):

* rx: MAVLink messages from the link (pymavlink's parser; bad bytes are counted and
  skipped): COMMAND_LONG -> ``Px4Vehicle.command`` -> COMMAND_ACK with its MAV_RESULT;
  SET_POSITION_TARGET_LOCAL_NED and LANDING_TARGET -> the vehicle; anything addressed to
  another system id is ignored (counted);
* flight: steps the vehicle at ``physics_hz`` and sends telemetry at PX4-like rates:
  HEARTBEAT 1 Hz (MAV_AUTOPILOT_PX4, quadrotor, custom_mode = PX4 main/sub mode),
  SYS_STATUS 1 Hz, EXTENDED_SYS_STATE 5 Hz, ATTITUDE and LOCAL_POSITION_NED 30 Hz,
  GLOBAL_POSITION_INT 5 Hz (a fixed home), DISTANCE_SENSOR 20 Hz (when it has one);
* video: the nadir camera at 30 fps, H.264 over RTP to ``video_to`` (the fake Bebop's
  encoder and packetizer, ``services.bebop_bridge.video``) and, with ``rtsp_port``, to
  every client playing ``rtsp://127.0.0.1:PORT/camera`` (``services.fake_autopilot.rtsp``);
  frames are rendered and encoded only while someone receives them.

Fault hooks for tests: ``inject(raw)`` writes raw bytes on the link; ``reboot(silent_s)``
restarts the autopilot's software (silent for ``silent_s``, boot time back to 0, streams
and mode forgotten); ``mute(True)`` stops all output; ``deafen(True)`` drops all input
(the companion's stream stops arriving, as when it dies or the cable is cut).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import random
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from helipad.h264 import H264Encoder
from services.bebop_bridge import mavproto as mp
from services.bebop_bridge.mavlink_defaults import PEER_CONNECT, PEER_VIDEO_TO
from services.bebop_bridge.mavproto import mav
from services.bebop_bridge.video import split_annexb, stream_video
from services.fake_autopilot.rtsp import RtspServer
from services.fake_autopilot.vehicle import AutopilotParams, Px4Vehicle
from services.fake_bebop.drone import Scene

log = logging.getLogger(__name__)

#: A fixed home for GLOBAL_POSITION_INT (ground tools want a position): Zurich, 408 m.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 408.0
EARTH_RADIUS_M = 6_378_137.0
#: Telemetry rates, Hz: HEARTBEAT + SYS_STATUS; EXTENDED_SYS_STATE + GLOBAL_POSITION_INT;
#: ATTITUDE + LOCAL_POSITION_NED; DISTANCE_SENSOR.
TELEMETRY_HZ = {"heartbeat": 1.0, "state": 5.0, "pose": 30.0, "range": 20.0}
#: Most physics steps taken in one turn before the backlog is dropped.
MAX_CATCH_UP_STEPS = 50


@dataclass(frozen=True)
class FakeAutopilotConfig:
    """What the fake talks on and how fast.

    Attributes
    ----------
    connect : str
        Its MAVLink endpoint. ``udpout:127.0.0.1:14540`` (default, ``PEER_CONNECT``) sends
        to a companion listening there, as PX4 SITL does; ``udpin:HOST:PORT`` /
        ``tcpin:HOST:PORT`` listen.
    video_to : str
        ``HOST:PORT`` the RTP/H.264 camera stream goes to ("" for none).
    rtsp_port : int or None
        Serve the camera over RTSP on this loopback port too (0 picks one: read
        ``FakeAutopilot.rtsp.port``); None for no RTSP server.
    rtsp_session_timeout_s : int
        The RTSP session timeout the server announces and enforces.
    physics_hz, fps : float, int
    render : bool
        Render the pad scene (False: the fake Bebop's cheap test pattern).
    """

    connect: str = PEER_CONNECT
    video_to: str = PEER_VIDEO_TO
    rtsp_port: int | None = None
    rtsp_session_timeout_s: int = 60
    physics_hz: float = 100.0
    fps: int = 30
    render: bool = True
    params: AutopilotParams = field(default_factory=AutopilotParams)
    scene: Scene = field(default_factory=Scene)


class FakeAutopilot:
    """A PX4-like vehicle on a MAVLink link. Use as a context manager or call ``close()``."""

    def __init__(
        self,
        config: FakeAutopilotConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = cfg = config or FakeAutopilotConfig()
        self._clock = clock
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._video_to = parse_host_port(cfg.video_to) if cfg.video_to else None
        self.vehicle = Px4Vehicle(cfg.scene, cfg.params, render=cfg.render)
        sysid = cfg.params.system_id
        try:
            self.link = mp.open_link(cfg.connect, sysid, mav.MAV_COMP_ID_AUTOPILOT1)
        except OSError as exc:
            raise OSError(f"{cfg.connect}: {exc}") from exc
        self.counters: dict[str, int] = {
            "rx": 0,
            "bad": 0,
            "wrong_target": 0,
            "commands": 0,
            "setpoints": 0,
            "setpoints_ignored": 0,
            "targets": 0,
            "targets_ignored": 0,
            "video_frames": 0,
            "reboots": 0,
        }
        self.acks: list[tuple[int, int]] = []  # (command, result), in order
        self.setpoint_times: collections.deque[float] = collections.deque(maxlen=200_000)
        self.target_times: collections.deque[float] = collections.deque(maxlen=200_000)
        self._boot_s = clock()
        self._silent_until = 0.0
        self._muted = False
        self._deaf = False
        self._video_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        cam = self.vehicle.sim.camera
        self.rtsp: RtspServer | None = None
        if cfg.rtsp_port is not None:
            try:
                self.rtsp = RtspServer(
                    cfg.rtsp_port,
                    parameter_sets=parameter_sets(cam.width_px, cam.height_px, cfg.fps),
                    session_timeout_s=cfg.rtsp_session_timeout_s,
                    clock=clock,
                )
            except OSError as exc:
                self.link.close()
                self._video_sock.close()
                raise OSError(f"RTSP port {cfg.rtsp_port}: {exc}") from exc
        self._threads = [
            threading.Thread(target=self._rx_loop, name="fap-rx", daemon=True),
            threading.Thread(target=self._flight_loop, name="fap-flight", daemon=True),
        ]
        if self._video_to is not None or self.rtsp is not None:
            self._threads.append(
                threading.Thread(target=self._video_loop, name="fap-video", daemon=True)
            )
        for t in self._threads:
            t.start()

    # -- lifecycle --------------------------------------------------------------------

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=3.0)
        with contextlib.suppress(OSError):
            self.link.close()
        self._video_sock.close()
        if self.rtsp is not None:
            self.rtsp.close()

    def __enter__(self) -> FakeAutopilot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- fault hooks ------------------------------------------------------------------

    def inject(self, raw: bytes) -> None:
        """Write raw bytes on the link (garbage tests)."""
        with self._send_lock, contextlib.suppress(OSError):
            self.link.write(raw)

    def reboot(self, silent_s: float = 2.0) -> None:
        """Restart the autopilot software: silent ``silent_s``, then back with boot time 0."""
        now = self._clock()
        with self._lock:
            self.vehicle.reboot(now)
            self._silent_until = now + silent_s
            self._boot_s = now + silent_s
            self.counters["reboots"] += 1
        log.warning("fake autopilot: rebooting (silent %.1f s)", silent_s)

    def mute(self, muted: bool) -> None:
        self._muted = muted

    def deafen(self, deaf: bool) -> None:
        self._deaf = deaf

    # -- receiving --------------------------------------------------------------------

    def _rx_loop(self) -> None:
        sysid = self.config.params.system_id
        while not self._stop.is_set():
            try:
                msg = self.link.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError) as exc:  # a closed socket, a mangled frame
                if self._stop.is_set():
                    return
                log.debug("rx error: %s", exc)
                self.counters["bad"] += 1
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters["bad"] += 1
                continue
            self.counters["rx"] += 1
            now = self._clock()
            if now < self._silent_until or self._deaf:
                self.counters["dropped"] = self.counters.get("dropped", 0) + 1
                continue  # rebooting (nobody listens) or input cut
            target = getattr(msg, "target_system", None)
            if target is not None and target not in (0, sysid):
                self.counters["wrong_target"] += 1
                continue
            with self._lock:
                self._handle(msg, kind, now)

    def _handle(self, msg: object, kind: str, now: float) -> None:
        v = self.vehicle
        if kind == "COMMAND_LONG":
            self.counters["commands"] += 1
            params = tuple(float(getattr(msg, f"param{i}")) for i in range(1, 8))
            cmd = int(msg.command)  # type: ignore[attr-defined]
            result = v.command(cmd, params, now)
            if cmd == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and result == mav.MAV_RESULT_ACCEPTED:
                self.reboot()
            self.acks.append((cmd, result))
            sender = msg.get_srcSystem(), msg.get_srcComponent()  # type: ignore[attr-defined]
            self._send(mav.MAVLink_command_ack_message(cmd, result, 0, 0, *sender))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            ok = v.on_setpoint(msg, now)
            self.counters["setpoints" if ok else "setpoints_ignored"] += 1
            if ok:
                self.setpoint_times.append(now)
        elif kind == "LANDING_TARGET":
            ok = v.on_landing_target(msg, now)
            self.counters["targets" if ok else "targets_ignored"] += 1
            if ok:
                self.target_times.append(now)

    # -- sending ----------------------------------------------------------------------

    def _send(self, msg: object) -> None:
        if self._muted or self._clock() < self._silent_until:
            return
        with self._send_lock, contextlib.suppress(OSError):
            self.link.mav.send(msg)

    def _boot_ms(self, now: float) -> int:
        return max(0, int((now - self._boot_s) * 1000))

    def _flight_loop(self) -> None:
        # Physics catches up with the clock in fixed steps; telemetry runs on its own
        # schedules (by time, not by step count), so a slow machine slows neither.
        cfg = self.config
        dt = 1.0 / cfg.physics_hz
        sim_t = self._clock()
        due = dict.fromkeys(TELEMETRY_HZ, sim_t)
        while not self._stop.is_set():
            now = self._clock()
            with self._lock:
                steps = 0
                while sim_t + dt <= now and steps < MAX_CATCH_UP_STEPS:
                    sim_t += dt
                    self.vehicle.step(dt, sim_t)
                    steps += 1
                if steps == MAX_CATCH_UP_STEPS:
                    sim_t = now  # far behind (a stall): drop the backlog, never fast-forward
                kinds = [k for k, t in due.items() if now >= t]
                msgs = self._telemetry(kinds, now)
            for k in kinds:
                due[k] = max(due[k] + 1.0 / TELEMETRY_HZ[k], now)
            for m in msgs:
                self._send(m)
            self._stop.wait(max(0.0, min(sim_t + dt, *due.values()) - self._clock()))

    def _telemetry(self, kinds: list[str], now: float) -> list[object]:
        v = self.vehicle
        t_ms = self._boot_ms(now)
        out: list[object] = []
        if "heartbeat" in kinds:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mav.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0
            )
            status = mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY
            out.append(
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_QUADROTOR,
                    mav.MAV_AUTOPILOT_PX4,
                    base,
                    v.mode.custom_mode,
                    status,
                    3,
                )
            )
            battery = max(0, round(v.sim.telemetry().battery_percent))
            out.append(
                mav.MAVLink_sys_status_message(0, 0, 0, 500, 15800, -1, battery, 0, 0, 0, 0, 0, 0)
            )
        if "state" in kinds:
            out.append(
                mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_MC, v.landed_state)
            )
            n, e, d = v.position_ned()
            lat = HOME_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
            lon = HOME_LON_DEG + math.degrees(
                e / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG)))
            )
            vn, ve, vd = v.velocity_ned()
            out.append(
                mav.MAVLink_global_position_int_message(
                    t_ms,
                    int(lat * 1e7),
                    int(lon * 1e7),
                    int((HOME_ALT_M - d) * 1000),
                    int(-d * 1000),
                    int(vn * 100),
                    int(ve * 100),
                    int(vd * 100),
                    int(math.degrees(v.yaw_ned()) % 360 * 100),
                )
            )
        if "pose" in kinds:
            st = v.sim.world.drone.state
            out.append(
                mav.MAVLink_attitude_message(
                    t_ms,
                    float(st.roll_rad),
                    float(st.pitch_rad),
                    v.yaw_ned(),
                    0.0,
                    0.0,
                    -float(st.yaw_rate_radps),
                )
            )
            p, vel = v.position_ned(), v.velocity_ned()
            out.append(
                mav.MAVLink_local_position_ned_message(t_ms, *map(float, p), *map(float, vel))
            )
        if v.params.rangefinder and "range" in kinds:
            out.append(
                mav.MAVLink_distance_sensor_message(
                    t_ms,
                    5,
                    4000,
                    max(1, round(v.height_m() * 100)),
                    mav.MAV_DISTANCE_SENSOR_LASER,
                    0,
                    mav.MAV_SENSOR_ROTATION_PITCH_270,
                    0,
                )
            )
        return out

    def _video_loop(self) -> None:
        cam = self.vehicle.sim.camera
        target, rtsp = self._video_to, self.rtsp

        def grab(index: int) -> tuple[NDArray[np.uint8], float] | None:
            if target is None and (rtsp is None or not rtsp.playing):
                return None  # nobody receives: neither render nor encode
            with self._lock:
                return self.vehicle.sim.camera_image(index), self._clock()

        def send(packet: bytes) -> None:
            if target is not None:
                self._video_sock.sendto(packet, target)
            if rtsp is not None:
                rtsp.broadcast(packet)

        stream_video(
            grab,
            send,
            size_px=(cam.width_px, cam.height_px),
            fps=self.config.fps,
            ssrc=random.Random(self.config.scene.seed).getrandbits(32),
            stop=self._stop,
            clock=self._clock,
            counters=self.counters,
        )


def parse_host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"video_to: {text!r} is not HOST:PORT")
    return host, int(port)


def parameter_sets(width_px: int, height_px: int, fps: int) -> tuple[bytes, ...]:
    """The SPS and PPS ``stream_video``'s encoder puts in front of each IDR (for the SDP).

    They depend on the encoder's settings, not on the picture: one blank frame gives them.
    """
    unit = H264Encoder(width_px, height_px, fps).encode(np.zeros((height_px, width_px), np.uint8))
    return tuple(n for n in split_annexb(unit) if n[0] & 0x1F in (7, 8))
