"""The ``mavlink`` backend: a PX4 or ArduPilot vehicle over MAVLink 2 (pymavlink), camera apart.

Behind the same ``Backend`` interface and safety gate as ``sim`` and ``bebop``. The bridge
hands this backend the gate's output as a body velocity (``send_velocity``; ``None`` =
hover) instead of a PCMD: the autopilot has its own velocity loop.

Link (``--connect``: ``udp:``/``udpin:`` listen, ``udpout:``, ``tcp:``, or a serial device):
a HEARTBEAT of ours (MAV_TYPE_ONBOARD_CONTROLLER) every second; the vehicle is the first
system whose HEARTBEAT names a real autopilot (or the one ``--system-id`` names); its
autopilot (PX4 or ArduPilot) decides the mode numbers. Messages from any other system are
counted and ignored. The vehicle is ``connected`` while its heartbeats come within
``heartbeat_timeout_s``; a boot time (``time_boot_ms``) going backwards is a reboot.

``--mavlink-mode velocity``: a thread streams SET_POSITION_TARGET_LOCAL_NED (body frame:
PX4 ``MAV_FRAME_BODY_NED``, ArduPilot ``MAV_FRAME_BODY_OFFSET_NED``; velocity + yaw rate
only) at ``setpoint_hz`` while airborne: the newest gate output if younger than
``setpoint_max_age_s``, else zero. The offboard mode (PX4 OFFBOARD, ArduPilot GUIDED) is
asked for only once the stream has run ``stream_warmup_s`` with a real command in it; when
the gate says hover the vehicle is put in its hold (PX4 AUTO.LOITER, ArduPilot BRAKE)
and the stream carries zeros: a stale setpoint is never flown.

``--mavlink-mode target``: the tracker's pad (the centre of its 12 corners) becomes
LANDING_TARGET at ``target_hz`` (PX4: position in MAV_FRAME_LOCAL_NED from the local
position, as PX4's receiver requires; ArduPilot: MAV_FRAME_BODY_FRD with angles, distance
and the body offset), only while the newest track is younger than ``target_max_age_s``.
Once that stream has run ``stream_warmup_s`` and the gate obeys (the ibvs sees the pad),
the autopilot's own precision landing is started (PX4: MAV_CMD_NAV_LAND with precision
mode 2, required; ArduPilot: LAND, which uses PLND when enabled). The gate saying hover
before that -> hold.

After ``land()`` nothing re-enters offboard or precision landing until the next take-off
(land wins, as in the bridge). The vehicle leaving offboard / precision landing for a mode
we did not ask for (a pilot's switch, the autopilot's failsafe), an autopilot reboot or a
link loss in the air: ``overridden``, no mode request of ours at all (the pilot keeps the
vehicle) until the operator's ``cmd/resume`` (``resume()``) or the next take-off.

Altitude: DISTANCE_SENSOR (downward, current distance within its range) when one reports
(source ``rangefinder``), else -LOCAL_POSITION_NED.z + ``camera_height_landed_m``
(``local_position``). State: HEARTBEAT (armed, mode), EXTENDED_SYS_STATE (landed state),
SYS_STATUS (battery).

Camera (``--camera``): ``rtp://HOST:PORT`` / ``udp://HOST:PORT`` (H.264 over RTP, received
with ``services.bebop_bridge.video.VideoReceiver``), ``rtsp://[USER:PASS@]HOST[:PORT]/PATH``
(``services.bebop_bridge.rtsp.RtspCamera``, RTP into the same receiver; ``?transport=tcp``
interleaves it in the RTSP connection), a V4L2 device (``/dev/video0``), or ``sim``
(``SimCamera``: the simulator's renderer at the telemetry pose, the pad at home).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.pad import DEFAULT_PAD_SPEC, PadSpec
from helipad.pcmd import Pcmd
from helipad.servo import BEBOP2_MOUNT
from helipad.servo_settings import check_mount_offset
from schemas import Track
from services.bebop_bridge import mavproto as mp
from services.bebop_bridge.backend import AltitudeReading, Frame, Telemetry
from services.bebop_bridge.mavlink_defaults import (
    DEFAULT_CAMERA,
    DEFAULT_CONNECT,
    DEFAULT_MODE,
    DEFAULT_SYSTEM_ID,
    MODES,
)
from services.bebop_bridge.mavproto import mav
from services.bebop_bridge.pacing import FixedRate
from services.bebop_bridge.rtspwire import redact

log = logging.getLogger(__name__)

#: Frame period of the ``sim`` camera (the Bebop 2's 30 fps).
SIM_FRAME_PERIOD_S = 1.0 / 30.0
PX4, ARDUPILOT = "px4", "ardupilot"
#: Frames kept between two polls; older ones are dropped (``frames_skipped``).
FRAME_QUEUE = 4
#: Period of our own HEARTBEAT and of re-sent mode requests, seconds.
HEARTBEAT_PERIOD_S = 1.0
MODE_RETRY_S = 0.5
#: A hold that comes within this long of our own request for one is ours.
OWN_HOLD_S = 2.0


@dataclass(frozen=True)
class MavlinkOptions:
    """How to reach the vehicle and what to feed it (the bridge's ``--connect`` etc.)."""

    connect: str = DEFAULT_CONNECT
    mode: str = DEFAULT_MODE
    camera: str = DEFAULT_CAMERA
    system_id: int = DEFAULT_SYSTEM_ID  # 0: the first autopilot heard
    source_system: int = 1
    source_component: int = mav.MAV_COMP_ID_ONBOARD_COMPUTER
    setpoint_hz: float = 30.0
    target_hz: float = 30.0
    setpoint_max_age_s: float = 0.25
    target_max_age_s: float = 0.25
    stream_warmup_s: float = 0.5
    heartbeat_timeout_s: float = 3.0
    camera_height_landed_m: float = 0.05
    #: The camera's centre in body FLU (m): LANDING_TARGET is the pad's offset from the
    #: vehicle's centre, not the camera's (the servo's ``mount_offset_m``, same default).
    mount_offset_m: tuple[float, ...] = BEBOP2_MOUNT.offset_m
    takeoff_alt_m: float = 2.0
    color: bool = False

    def __post_init__(self) -> None:
        mp.parse_connect(self.connect)
        if self.mode not in MODES:
            raise ValueError(f"mavlink_mode: must be velocity or target, got {self.mode!r}")
        if not 0 <= self.system_id <= 255:
            raise ValueError(f"system_id: must be in [0, 255], got {self.system_id}")
        for name in ("setpoint_hz", "target_hz"):
            if not 20 <= getattr(self, name) <= 100:
                raise ValueError(f"{name}: must be in [20, 100], got {getattr(self, name)}")
        camera_source(self.camera)  # validates
        check_mount_offset(self.mount_offset_m)  # the servo's rule: one setting, one rule


def camera_source(text: str) -> tuple[str, Any]:
    """``("rtp", (host, port))``, ``("rtsp", url)``, ``("v4l2", device)`` or ``("sim", None)``
    for ``--camera``."""
    s = text.strip()
    if s == "sim":
        return "sim", None
    if s.lower().startswith("rtsp://"):
        from services.bebop_bridge.rtspwire import parse_rtsp_url

        parse_rtsp_url(s)  # validates
        return "rtsp", s
    for scheme in ("rtp://", "udp://"):
        if s.startswith(scheme):
            host, sep, port = s[len(scheme) :].rpartition(":")
            host = host.lstrip("@") or "0.0.0.0"
            if not sep or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"camera: {s!r} needs {scheme}HOST:PORT")
            return "rtp", (host, int(port))
    if s.startswith("/dev/video") or s.isdigit():
        return "v4l2", int(s) if s.isdigit() else s
    raise ValueError(
        f"camera: {s!r} is not rtp://HOST:PORT, udp://HOST:PORT, rtsp://HOST[:PORT]/PATH, "
        "/dev/videoN or sim"
    )


def options_from_settings(settings: Any) -> MavlinkOptions:
    """``MavlinkOptions`` from the bridge's settings (``BridgeSettings``)."""
    return MavlinkOptions(
        connect=settings.connect,
        mode=settings.mavlink_mode,
        camera=settings.camera,
        system_id=settings.system_id,
        color=bool(settings.color),
    )


@dataclass
class _Vehicle:
    """What the rx thread last heard from the vehicle."""

    sysid: int = 0
    compid: int = 0
    autopilot: str = ""
    armed: bool = False
    custom_mode: int = 0
    landed_state: int = mav.MAV_LANDED_STATE_UNDEFINED
    battery_pct: float = 100.0
    heartbeat_s: float = -math.inf
    boot_ms: int = -1
    ned: NDArray[np.float64] | None = None
    vel_ned: NDArray[np.float64] | None = None
    yaw_ned: float | None = None
    range_m: float | None = None
    range_s: float = -math.inf


class MavlinkBackend:
    """A MAVLink vehicle behind the ``Backend`` interface (see the module docstring)."""

    name = "mavlink"
    camera_id = "mavlink"

    def __init__(
        self,
        options: MavlinkOptions | Any,
        *,
        pad: PadSpec = DEFAULT_PAD_SPEC,
        camera: CameraIntrinsics = BEBOP2,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        epoch_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        opts = options if isinstance(options, MavlinkOptions) else options_from_settings(options)
        self.options = opts
        self.camera: CameraIntrinsics = camera
        self.pad = pad
        self._model_corners = pad.corners_m()
        self._monotonic_ns = monotonic_ns
        self._anchor_ns = epoch_ns()
        self._mono0_ns = monotonic_ns()
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._link: Any = None
        self._video: Any = None  # a VideoReceiver (rtp://) or an RtspCamera (rtsp://)
        self._receiver: Any = None  # the VideoReceiver of either, kept after stop for stats
        self._rtsp: Any = None  # the RtspCamera, kept after stop for stats
        self._v4l2: Any = None
        self._sim_camera: SimCamera | None = None
        self._next_sim_frame_s = 0.0
        self._v = _Vehicle()
        self._frames: collections.deque[Frame] = collections.deque()
        self._frame_seq = 0
        self._alt_seq = 0
        self._last_alt_s = -math.inf
        # the gate's newest output and the streams' state
        self._velocity: tuple[NDArray[np.float64], float] | None = None
        self._hover_asked = True
        self._track: tuple[Track, float] | None = None
        self._landing = False
        self._stream_since: float | None = None
        self._mode_asked_s = -math.inf
        self._hold_asked_s = -math.inf
        self._precland_asked = False
        #: custom_mode asked for by the last DO_SET_MODE (taken as the mode once acknowledged:
        #: the vehicle's heartbeat, which says it too, comes only once a second).
        self._mode_pending: int | None = None
        self._offboard_asked = False
        #: The vehicle left the offboard mode (or precision landing) for a mode we did not
        #: ask for: a pilot's switch or the autopilot's failsafe. Final until the next
        #: take-off: the companion never takes control back by itself.
        self.overridden = False
        self._hold_since_ns: int | None = None
        self._was_connected = False
        self._last_frame_ns: int | None = None
        #: Intervals (s) between consecutive setpoints / landing targets sent.
        self.setpoint_sent_s: collections.deque[float] = collections.deque(maxlen=20_000)
        self.target_sent_s: collections.deque[float] = collections.deque(maxlen=20_000)
        self.acks: collections.deque[tuple[int, int]] = collections.deque(maxlen=200)
        self.frames_skipped = 0
        self.counters: dict[str, int] = {
            "rx": 0,
            "bad_data": 0,
            "other_system": 0,
            "reboots": 0,
            "link_losses": 0,
            "zero_setpoints": 0,
            "setpoints": 0,
            "targets": 0,
            "mode_requests": 0,
            "holds": 0,
        }

    # -- Backend ----------------------------------------------------------------------

    def start(self) -> None:
        """Open the link and the camera; the threads run until ``stop``.

        Raises
        ------
        ConnectionError
            If the link or the camera cannot be opened (nothing is left open).
        """
        try:
            self._link = mp.open_link(
                self.options.connect, self.options.source_system, self.options.source_component
            )
        except (OSError, ValueError) as exc:
            raise ConnectionError(f"mavlink: cannot open {self.options.connect}: {exc}") from exc
        try:
            self._open_camera()
        except (OSError, ValueError, RuntimeError) as exc:
            self.stop()
            raise ConnectionError(f"mavlink: camera {redact(self.options.camera)}: {exc}") from exc
        self._stop.clear()
        targets = [self._rx_loop, self._tx_loop]
        if camera_source(self.options.camera)[0] == "v4l2":
            targets.append(self._v4l2_loop)
        self._threads = [
            threading.Thread(target=t, name=f"mavlink-{t.__name__}", daemon=True) for t in targets
        ]
        for t in self._threads:
            t.start()
        log.info(
            "mavlink: link %s, mode %s, camera %s",
            self.options.connect,
            self.options.mode,
            redact(self.options.camera),
        )

    def stop(self) -> None:
        """Put the vehicle in its hold if flying offboard, close everything; idempotent."""
        if self._link is not None and self.connected and self._in_offboard():
            self._ask_hold(time.monotonic(), force=True)
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []
        link, video, cap = self._link, self._video, self._v4l2
        self._link = self._video = self._v4l2 = None
        if link is not None:
            link.close()
        if video is not None:
            video.close()
        if cap is not None:
            cap.release()

    @property
    def frames_lost(self) -> int:
        """Video units the depacketiser dropped (a packet lost, a unit without its IDR)."""
        rx = self._receiver
        return 0 if rx is None else int(rx.depacketizer.stats.units_dropped)

    @property
    def camera_losses(self) -> int:
        """Times the ``rtsp://`` stream was lost while playing (it is set up again)."""
        return 0 if self._rtsp is None else int(self._rtsp.counters["losses"])

    def clock_ns(self) -> int:
        return self._anchor_ns + (self._monotonic_ns() - self._mono0_ns)

    def poll(self) -> Telemetry:
        out = Telemetry()
        now = time.monotonic()
        with self._lock:
            v = self._v
            frames = list(self._frames)
            self._frames.clear()
            out.connected = self.connected
            out.flying_state = self._flying_state()
            out.battery_pct = v.battery_pct
            alt = self._altitude(now)
            if v.vel_ned is not None and v.yaw_ned is not None:
                b = mp.ned_to_body(v.vel_ned, v.yaw_ned)
                out.speed_body_mps = np.array([b[0], -b[1]])
        if alt is not None:
            out.altitudes.append(alt)
        if self._sim_camera is not None and now >= self._next_sim_frame_s:
            self._next_sim_frame_s = max(self._next_sim_frame_s + SIM_FRAME_PERIOD_S, now)
            frames += self._render_sim()
        for f in frames:
            if self._hold_since_ns is not None and f.stamp_ns > self._hold_since_ns:
                log.info("mavlink: first frame since the link came back; setpoints pass again")
                self._hold_since_ns = None
            out.frames.append(f)
        return out

    def next_frame_in_s(self) -> float:
        return 0.01

    def send_pcmd(self, pcmd: Pcmd) -> None:
        """Not used: the bridge calls ``send_velocity`` on this backend (a PCMD hovers)."""
        if pcmd.flag == 0:
            self.send_velocity(None)

    def send_velocity(self, v_body: NDArray[np.float64] | None) -> None:
        """The gate's output (body FLU vx, vy, vz, yaw rate) or None for hover."""
        now = time.monotonic()
        with self._lock:
            if v_body is None:
                self._velocity = None
                self._hover_asked = True
            else:
                self._velocity = (np.asarray(v_body, dtype=np.float64).copy(), now)
                self._hover_asked = False

    def on_track(self, track: Track) -> None:
        """The tracker's newest output (target mode feeds LANDING_TARGET from it)."""
        with self._lock:
            self._track = (track, time.monotonic()) if track.status == "tracking" else None

    def takeoff(self) -> None:
        v = self._v
        if not self.connected:
            log.error("mavlink: take-off not sent: no vehicle")
            return
        with self._lock:
            self._landing = False
            self._precland_asked = False
            self.overridden = False
            self._velocity = None
        if v.autopilot == ARDUPILOT:
            self._set_mode(mp.COPTER_MODES["GUIDED"], 0)
        self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        alt = math.nan if v.autopilot == PX4 else self.options.takeoff_alt_m  # PX4: MIS_TAKEOFF_ALT
        self._command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)

    def resume(self) -> None:
        """The operator's ``cmd/resume``: offboard / precision landing may be asked again."""
        with self._lock:
            if self.overridden:
                log.info("mavlink: resume: the offboard mode may be asked for again")
            self.overridden = False

    def land(self) -> None:
        with self._lock:
            self._landing = True
            self._velocity = None
        precision = 2 if self.options.mode == "target" else 0
        if self._v.autopilot == ARDUPILOT:
            self._set_mode(mp.COPTER_MODES["LAND"], 0)
        else:
            self._command(
                mav.MAV_CMD_NAV_LAND, 0, precision, 0, math.nan, math.nan, math.nan, math.nan
            )
        log.info("mavlink: land sent (precision mode %d)", precision)

    def emergency(self) -> None:
        # DANGER: a forced disarm stops the motors in the air.
        self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, mp.FORCE_DISARM)
        log.warning("mavlink: forced disarm sent (motors cut)")

    # -- what tests and the summary read ----------------------------------------------

    @property
    def connected(self) -> bool:
        return self._v.sysid != 0 and (
            time.monotonic() - self._v.heartbeat_s <= self.options.heartbeat_timeout_s
        )

    @property
    def autopilot(self) -> str:
        return self._v.autopilot

    @property
    def vehicle_mode(self) -> str:
        v = self._v
        if v.autopilot == PX4:
            return mp.Px4Mode.from_custom_mode(v.custom_mode).name
        names = {n: k for k, n in mp.COPTER_MODES.items()}
        return names.get(v.custom_mode, f"MODE{v.custom_mode}")

    @property
    def holding(self) -> bool:
        """Hover forced after a reboot/link loss until a new frame arrives."""
        return self._hold_since_ns is not None

    # -- rx ---------------------------------------------------------------------------

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._link.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:
                if self._stop.is_set():
                    return
                self.counters["bad_data"] += 1
                log.debug("mavlink rx: %s", exc)
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind in ("BAD_DATA", "UNKNOWN_MSG") or kind.startswith("UNKNOWN"):
                self.counters["bad_data"] += 1
                continue
            self.counters["rx"] += 1
            with self._lock:
                self._on_message(msg, kind, time.monotonic())

    def _on_message(self, msg: Any, kind: str, now: float) -> None:
        v = self._v
        src = msg.get_srcSystem()
        if v.sysid == 0:
            if kind != "HEARTBEAT" or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
                return
            if self.options.system_id and src != self.options.system_id:
                self.counters["other_system"] += 1
                return
            v.sysid, v.compid = src, msg.get_srcComponent()
            v.autopilot = PX4 if msg.autopilot == mav.MAV_AUTOPILOT_PX4 else ARDUPILOT
            log.info("mavlink: vehicle %d (%s) found", src, v.autopilot)
        if src != v.sysid:
            self.counters["other_system"] += 1
            return
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != v.compid:
                return  # a camera, a gimbal... of the same vehicle
            if not self._was_connected:
                self._on_link_back(now, "heartbeat back")
            self._was_connected = True
            v.heartbeat_s = now
            v.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            self._on_mode(int(msg.custom_mode))
        elif kind == "EXTENDED_SYS_STATE":
            v.landed_state = int(msg.landed_state)
        elif kind == "SYS_STATUS":
            if msg.battery_remaining >= 0:
                v.battery_pct = float(msg.battery_remaining)
        elif kind == "LOCAL_POSITION_NED":
            self._on_boot_ms(int(msg.time_boot_ms), now)
            v.ned = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
            v.vel_ned = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
        elif kind == "ATTITUDE":
            self._on_boot_ms(int(msg.time_boot_ms), now)
            v.yaw_ned = float(msg.yaw)
        elif kind == "DISTANCE_SENSOR":
            if msg.orientation == mav.MAV_SENSOR_ROTATION_PITCH_270 and (
                msg.min_distance <= msg.current_distance <= msg.max_distance
            ):
                v.range_m, v.range_s = msg.current_distance / 100.0, now
        elif kind == "COMMAND_ACK":
            self.acks.append((int(msg.command), int(msg.result)))
            if msg.command == mav.MAV_CMD_DO_SET_MODE and self._mode_pending is not None:
                if msg.result == mav.MAV_RESULT_ACCEPTED:
                    self._on_mode(self._mode_pending)
                self._mode_pending = None
            if msg.result != mav.MAV_RESULT_ACCEPTED:
                log.warning("mavlink: command %d refused (result %d)", msg.command, msg.result)

    def _on_boot_ms(self, boot_ms: int, now: float) -> None:
        v = self._v
        if v.boot_ms >= 0 and boot_ms + 1000 < v.boot_ms:
            self.counters["reboots"] += 1
            log.warning(
                "mavlink: the autopilot rebooted (boot time %d -> %d ms)", v.boot_ms, boot_ms
            )
            self._on_link_back(now, "reboot")
        v.boot_ms = boot_ms

    def _on_mode(self, custom_mode: int) -> None:
        v = self._v
        was_ours = self._in_offboard() or self._in_precland()
        v.custom_mode = custom_mode
        if not was_ours or self._in_offboard() or self._in_precland() or self.overridden:
            return
        asked_hold = time.monotonic() - self._hold_asked_s < OWN_HOLD_S
        if custom_mode == self._mode_pending or (custom_mode == self._hold_mode() and asked_hold):
            return  # the mode we asked for
        if self._landing:
            return  # our land command: the autopilot's landing mode
        self.overridden = True
        log.warning(
            "mavlink: the vehicle left %s for %s, not asked by us (a pilot or a "
            "failsafe): no offboard or precision landing until the next take-off",
            "the offboard mode" if not self._precland_asked else "precision landing",
            self.vehicle_mode,
        )

    def _in_precland(self) -> bool:
        v = self._v
        if v.autopilot == PX4:
            return mp.Px4Mode.from_custom_mode(v.custom_mode) == mp.PX4_PRECLAND
        return self._precland_asked and v.custom_mode == mp.COPTER_MODES["LAND"]

    def _hold_mode(self) -> int:
        if self._v.autopilot == PX4:
            return mp.PX4_HOLD.custom_mode
        return mp.COPTER_MODES["BRAKE"]

    def _on_link_back(self, now: float, why: str) -> None:
        # Hold until a frame newer than this; offboard must be asked for again.
        if self._v.heartbeat_s > -math.inf:
            self._hold_since_ns = self.clock_ns()
            self._stream_since = None
            self._mode_asked_s = -math.inf
            self._precland_asked = False
            self._offboard_asked = False
            self._v.custom_mode = self._hold_mode()
            if self._airborne() and not self._landing:
                self.overridden = True
            log.warning("mavlink: %s: holding (until cmd/resume or the next take-off)", why)

    # -- tx ---------------------------------------------------------------------------

    def _tx_loop(self) -> None:
        opts = self.options
        period = 1.0 / (opts.setpoint_hz if opts.mode == "velocity" else opts.target_hz)
        next_hb = time.monotonic()
        schedule = FixedRate(period, next_hb)
        last_sent: float | None = None
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._send(
                    mav.MAVLink_heartbeat_message(
                        mav.MAV_TYPE_ONBOARD_CONTROLLER,
                        mav.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mav.MAV_STATE_ACTIVE,
                        3,
                    )
                )
                next_hb = now + HEARTBEAT_PERIOD_S
            if not self.connected and self._was_connected and self._v.sysid:
                self._was_connected = False
                self.counters["link_losses"] += 1
                log.warning(
                    "mavlink: no heartbeat for %.1f s: link lost (the autopilot's own "
                    "failsafe flies)",
                    opts.heartbeat_timeout_s,
                )
            try:
                tick = self._tick_velocity if opts.mode == "velocity" else self._tick_target
                sent = tick(now)
            except Exception:  # the stream pauses; the autopilot's failsafe holds meanwhile
                log.exception("mavlink: stream tick failed")
                sent = False
            if sent:
                if last_sent is not None:
                    (
                        self.setpoint_sent_s if opts.mode == "velocity" else self.target_sent_s
                    ).append(now - last_sent)
                last_sent = now
            else:
                last_sent = None
            schedule.advance(time.monotonic())
            self._stop.wait(max(0.0, schedule.next_s - time.monotonic()))

    def _airborne(self) -> bool:
        return self._flying_state() in ("hovering", "flying")

    def _tick_velocity(self, now: float) -> bool:
        """One setpoint of the stream (True if one was sent) and the mode it needs."""
        opts = self.options
        with self._lock:
            if not self.connected or not self._airborne() or self._landing:
                self._stream_since = None
                return False
            vel = self._velocity
            fresh = vel is not None and now - vel[1] <= opts.setpoint_max_age_s
            obey = (
                fresh
                and not self._hover_asked
                and self._hold_since_ns is None
                and not self.overridden
            )
            v_flu = vel[0] if (obey and vel is not None) else np.zeros(4)
            if self._stream_since is None:
                self._stream_since = now
            stream_ok = now - self._stream_since >= opts.stream_warmup_s
        frame = (
            mav.MAV_FRAME_BODY_OFFSET_NED
            if self._v.autopilot == ARDUPILOT
            else mav.MAV_FRAME_BODY_NED
        )
        vx, vy, vz, yaw_rate = (float(c) for c in mp.flu_to_frd(v_flu))
        self._send(
            mav.MAVLink_set_position_target_local_ned_message(
                self._boot_ms(),
                self._v.sysid,
                self._v.compid,
                frame,
                mp.VELOCITY_YAW_RATE_MASK,
                0.0,
                0.0,
                0.0,
                vx,
                vy,
                vz,
                0.0,
                0.0,
                0.0,
                0.0,
                yaw_rate,
            )
        )
        self.counters["setpoints" if obey else "zero_setpoints"] += 1
        retry = now - self._mode_asked_s > MODE_RETRY_S
        if obey and stream_ok and not self._in_offboard() and retry:
            self._mode_asked_s = now
            self._ask_offboard()
        elif not obey and not self.overridden and (self._in_offboard() or self._offboard_asked):
            self._ask_hold(now)
        return True

    def _tick_target(self, now: float) -> bool:
        opts = self.options
        with self._lock:
            tr = self._track
            v = self._v
            fresh = tr is not None and now - tr[1] <= opts.target_max_age_s
            ready = (
                self.connected
                and fresh
                and v.ned is not None
                and v.yaw_ned is not None
                and self._hold_since_ns is None
            )
            depth = self._depth_m(now)
            if not ready or depth is None or depth <= 0.1:
                self._stream_since = None if not fresh else self._stream_since
                msg = None
            else:
                assert tr is not None and v.ned is not None and v.yaw_ned is not None
                msg = self._landing_target(tr[0], depth, v.ned, v.yaw_ned)
                if self._stream_since is None:
                    self._stream_since = now
            since = self._stream_since
            stream_ok = since is not None and now - since >= opts.stream_warmup_s
            obey = (
                self._velocity is not None
                and not self._hover_asked
                and now - self._velocity[1] <= opts.setpoint_max_age_s
                and not self.overridden
            )
            airborne, landing = self._airborne(), self._landing
        if msg is not None:
            self._send(msg)
            self.counters["targets"] += 1
        if airborne and not landing:
            if obey and stream_ok and not self._precland_asked:
                self._precland_asked = True
                self._command(mav.MAV_CMD_NAV_LAND, 0, 2, 0, math.nan, math.nan, math.nan, math.nan)
                log.info("mavlink: LANDING_TARGET streaming; precision landing asked")
            elif not obey and self._precland_asked and not self.overridden:
                self._precland_asked = False
                self._ask_hold(now, force=True)
        return msg is not None

    def _landing_target(
        self, track: Track, depth_m: float, ned: NDArray[np.float64], yaw: float
    ) -> Any:
        corners_uv = track.corners_array()
        cam = self.camera
        xy = np.column_stack(
            [(corners_uv[:, 0] - cam.cx_px) / cam.fx_px, (corners_uv[:, 1] - cam.cy_px) / cam.fy_px]
        )
        fix = mp.target_fix(
            xy.mean(axis=0),
            depth_m,
            camera_forward_m=self.options.mount_offset_m[0],
            camera_right_m=-self.options.mount_offset_m[1],
            corners_xy=xy,
            model_corners_m=self._model_corners,
        )
        q = mp.yaw_quaternion(yaw + fix.yaw_in_image_rad)
        t_us = track.stamp_ns // 1000
        if self._v.autopilot == PX4:
            pos = ned + mp.body_to_ned(fix.body_frd_m, yaw)
            frame, xyz = mav.MAV_FRAME_LOCAL_NED, pos
            distance = fix.distance_m
        else:
            # ArduPilot divides x, y, z by distance for its line-of-sight unit vector.
            frame, xyz = mav.MAV_FRAME_BODY_FRD, fix.body_frd_m
            distance = float(np.linalg.norm(xyz))
        return mav.MAVLink_landing_target_message(
            t_us,
            0,
            frame,
            fix.angle_x_rad,
            fix.angle_y_rad,
            distance,
            0.0,
            0.0,
            float(xyz[0]),
            float(xyz[1]),
            float(xyz[2]),
            q,
            mav.LANDING_TARGET_TYPE_VISION_FIDUCIAL,
            1,
        )

    # -- modes and commands -----------------------------------------------------------

    def _in_offboard(self) -> bool:
        v = self._v
        if v.autopilot == PX4:
            return mp.Px4Mode.from_custom_mode(v.custom_mode) == mp.PX4_OFFBOARD
        return v.custom_mode == mp.COPTER_MODES["GUIDED"]

    def _ask_offboard(self) -> None:
        self.counters["mode_requests"] += 1
        self._offboard_asked = True
        if self._v.autopilot == PX4:
            self._set_mode(mp.PX4_OFFBOARD.main, mp.PX4_OFFBOARD.sub)
        else:
            self._set_mode(mp.COPTER_MODES["GUIDED"], 0)

    def _ask_hold(self, now: float, *, force: bool = False) -> None:
        if not force and now - self._hold_asked_s < MODE_RETRY_S:
            return
        self._hold_asked_s = now
        self._offboard_asked = False
        self.counters["holds"] += 1
        if self._v.autopilot == PX4:
            self._set_mode(mp.PX4_HOLD.main, mp.PX4_HOLD.sub)
        else:
            self._set_mode(mp.COPTER_MODES["BRAKE"], 0)

    def _set_mode(self, main: int, sub: int) -> None:
        with self._lock:
            self._mode_pending = (
                mp.Px4Mode(main, sub).custom_mode if self._v.autopilot == PX4 else main
            )
        self._command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def _command(self, command: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        v = self._v
        self._send(mav.MAVLink_command_long_message(v.sysid, v.compid, command, 0, *p))

    def _send(self, msg: Any) -> None:
        link = self._link
        if link is None:
            return
        with self._send_lock:
            try:
                link.mav.send(msg)
            except OSError as exc:
                log.debug("mavlink send: %s", exc)

    def _boot_ms(self) -> int:
        return int((self._monotonic_ns() - self._mono0_ns) // 1_000_000) & 0xFFFFFFFF

    # -- state ------------------------------------------------------------------------

    def _flying_state(self) -> str:
        v = self._v
        if v.sysid == 0:
            return "unknown"
        ls = v.landed_state
        if ls == mav.MAV_LANDED_STATE_ON_GROUND:
            return "landed"
        if ls == mav.MAV_LANDED_STATE_TAKEOFF:
            return "takingoff"
        if ls == mav.MAV_LANDED_STATE_LANDING:
            return "landing"
        if ls == mav.MAV_LANDED_STATE_IN_AIR:
            speed = 0.0 if v.vel_ned is None else float(np.linalg.norm(v.vel_ned))
            return "flying" if speed > 0.2 else "hovering"
        return "hovering" if v.armed else "landed"

    def _height(self, now: float) -> tuple[float, str] | None:
        """The camera's height and its source: a fresh rangefinder, else the local position."""
        v = self._v
        if v.range_m is not None and now - v.range_s <= 0.5:
            return v.range_m, "rangefinder"
        if v.ned is not None:
            return self._camera_height_m(v.ned), "local_position"
        return None

    def _camera_height_m(self, ned: NDArray[np.float64]) -> float:
        """The camera's height over the ground at a NED position (the landed height at least)."""
        return max(0.0, -float(ned[2])) + self.options.camera_height_landed_m

    def _depth_m(self, now: float) -> float | None:
        height = self._height(now)
        return None if height is None else height[0]

    def _altitude(self, now: float) -> AltitudeReading | None:
        # 5 Hz, as the other backends report altitude.
        if now - self._last_alt_s < 0.2:
            return None
        height = self._height(now)
        if height is None:
            return None
        z, source = height
        self._last_alt_s = now
        reading = AltitudeReading(self._alt_seq, self.clock_ns(), z, source)
        self._alt_seq += 1
        return reading

    # -- camera -----------------------------------------------------------------------

    def _open_camera(self) -> None:
        kind, where = camera_source(self.options.camera)
        if kind == "rtp":
            from services.bebop_bridge.video import VideoReceiver

            host, port = where
            self._video = VideoReceiver(
                port,
                host=host,
                clock_ns=self.clock_ns,
                on_frame=self._on_video,
                color=self.options.color,
            )
            self._receiver = self._video
        elif kind == "rtsp":
            from services.bebop_bridge.rtsp import RtspCamera

            camera = RtspCamera(
                where, clock_ns=self.clock_ns, on_frame=self._on_video, color=self.options.color
            )
            camera.start()  # a refused or unreachable stream fails the start, in one line
            self._video, self._receiver, self._rtsp = camera, camera.receiver, camera
        elif kind == "v4l2":
            import cv2

            cap = cv2.VideoCapture(where, cv2.CAP_V4L2)
            if not cap.isOpened():
                raise OSError(f"cannot open V4L2 device {where}")
            self._v4l2 = cap
        else:
            self._sim_camera = SimCamera(self.pad, self.camera, color=self.options.color)

    def _render_sim(self) -> list[Frame]:
        """The simulator's camera at the vehicle's telemetry pose (none before a pose)."""
        with self._lock:
            ned, yaw = self._v.ned, self._v.yaw_ned
        if self._sim_camera is None or ned is None or yaw is None:
            return []
        height = self._camera_height_m(ned)
        image = self._sim_camera.render(float(ned[0]), float(ned[1]), height, yaw)
        frame = Frame(self._frame_seq, self.clock_ns(), image)  # stamped once rendered
        self._frame_seq += 1
        return [frame]

    def _on_video(self, vf: Any) -> None:
        self._push_frame(vf.first_arrival_ns, vf.image)

    def _push_frame(self, stamp_ns: int, image: NDArray[np.uint8]) -> None:
        with self._lock:
            if len(self._frames) >= FRAME_QUEUE:
                self._frames.popleft()
                self.frames_skipped += 1
            self._frames.append(Frame(self._frame_seq, stamp_ns, image))
            self._frame_seq += 1
            self._last_frame_ns = stamp_ns

    def _v4l2_loop(self) -> None:
        import cv2

        while not self._stop.is_set():
            cap = self._v4l2
            if cap is None:
                return
            ok, image = cap.read()
            stamp = self.clock_ns()
            if not ok:
                self._stop.wait(0.05)
                continue
            if image.ndim == 3 and not self.options.color:
                image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            self._push_frame(stamp, image)


class SimCamera:
    """``--camera sim``: the simulator's renderer at a pose in the vehicle's local NED frame.

    The pad lies at the local origin (home: where the vehicle armed); the renderer's
    world is x north, y west, z up, so a NED pose (n, e, yaw) is (n, -e, -yaw) there.
    """

    def __init__(
        self, pad: PadSpec, camera: CameraIntrinsics, *, color: bool = False, seed: int = 0
    ) -> None:
        from helipad.render import RenderConditions, make_background

        self.pad, self.camera, self.color = pad, camera, color
        self._rng = np.random.default_rng(seed)
        self._conditions = RenderConditions.clean()
        self._background = make_background(
            camera,
            np.random.default_rng(seed + 1),
            keep_clear=((0.0, 0.0, 1.5 * pad.ring_outer_radius_m),),
        )

    def render(
        self, north_m: float, east_m: float, height_m: float, yaw_ned_rad: float
    ) -> NDArray[np.uint8]:
        from helipad.geometry import CameraPose, PadPose
        from helipad.render import render_view

        pose = CameraPose(north_m, -east_m, max(height_m, 0.02), -yaw_ned_rad)
        return render_view(
            self.pad,
            self.camera,
            pose,
            PadPose(0.0, 0.0, 0.0),
            self._rng,
            self._conditions,
            background=self._background,
            color=self.color,
        ).image
