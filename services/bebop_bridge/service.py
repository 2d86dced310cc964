"""The bridge service: owns the vehicle, publishes its sensors, obeys commands safely.

Publishes ``camera/image`` (every frame the backend delivers, 30 Hz), ``camera/video``
(with the bebop backend: every H.264 access unit its frames were decoded from, each
before its frame; not when the frames are rectified, since then they are not what the
units decode to), ``camera/info``
(at start and every second), ``altitude`` (5 Hz), ``state`` (on change and twice a
second), ``bridge/status`` (``BridgeStatus``: once a second, on a flying-state change
and right after every operator command, so the sender sees it acknowledged) and,
with the sim backend, ``sim/truth`` (one per frame). Obeys ``cmd/velocity`` through
``helipad.pcmd.VelocityLoop`` (velocity -> PCMD at 20 Hz) behind the ``SafetyGate``
(emergency latch, operator hover hold, ibvs liveliness, watchdog, clamping, malformed
commands dropped), and ``cmd/takeoff``, ``cmd/land``, ``cmd/hover``, ``cmd/resume``,
``cmd/emergency`` (see ``services.bebop_bridge.safety`` for what each one does).

Command order: the velocity commands drained in one loop turn are judged first, then
the other commands of that turn in the order of their ``stamp_ns``, so a hover (or a
land, an emergency) received together with velocity commands takes effect before the
next PCMD, and a hover sent after a resume is not undone by it.

Latency: for every accepted velocity command the bridge records
``backend.clock_ns() - cmd.stamp_ns``: the command's frame stamp -> command received
here, on the backend's clock. The simulator stamps a frame at its capture, so there
it is frame capture -> command (the video link's latency in it); the Bebop backend
stamps one at its capture too once the drone's clock is synced over RTCP, at the
arrival of its first packet before (each frame says which, ``Frame.stamp_kind``;
``FRAME_STAMPS`` is a backend's kind when its frames do not say). The stats count the
latency samples by the kind of their frame's stamp (``latency_stamps``) and name what
the latency is from (``latency_from``: ``capture``, ``arrival``, or ``mixed``), with
the backend's clock sync when it has one (``clock_sync``). Its p50/p95/p99 travel on
``bridge/status`` (the source ``helipad up`` reads), are logged at exit and, with
``--stats-file``, written there as JSON. The stats also hold frame available ->
command (``latency_available_ms``): from the bridge's publishing of the frame a command
was computed on, the on-board software's own share, without the camera's or the
simulator's render time (commands stamped with an altitude's instant are not in it).
"""

from __future__ import annotations

import collections
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraModel
from helipad.pad import DEFAULT_PAD
from helipad.pcmd import HOVER, VelocityLoop
from helipad.servo import BEBOP2_MOUNT
from helipad.sim.scenarios import DEFAULT_SCENARIO
from helipad.stats import percentiles
from schemas import (
    Altitude,
    BridgeStatus,
    CameraImage,
    CameraInfo,
    EmergencyCommand,
    HoverCommand,
    LandCommand,
    ResumeCommand,
    SimTruth,
    TakeoffCommand,
    Track,
    VehicleState,
    VelocityCommand,
)
from schemas.io import service_io
from schemas.messages import AIRBORNE, CameraVideo
from services.bebop_bridge.arsdk.discovery import BEBOP_DEFAULT_IP, DEFAULT_DISCOVERY_PORT
from services.bebop_bridge.backend import Backend, Telemetry
from services.bebop_bridge.mavlink_defaults import (
    DEFAULT_CAMERA,
    DEFAULT_CONNECT,
    DEFAULT_MODE,
    DEFAULT_SYSTEM_ID,
)
from services.bebop_bridge.safety import SafetyGate, SafetyLimits
from services.common.node import Node
from services.common.runner import serve
from services.common.settings import ServiceSettings

if TYPE_CHECKING:
    from helipad.calibrate import Rectifier

SERVICE = "bebop_bridge"
#: Most latency samples kept (about an hour of commands at 30 Hz).
MAX_LATENCY_SAMPLES = 120_000
#: Frames whose publishing instant is kept for ``latency_available_ms`` (2 s at 30 fps:
#: a command computed on an older frame is not counted there).
PUBLISHED_KEPT = 60
#: Something due within this much of now is due now (float sums of periods never land
#: exactly on the clock; waiting out a sub-microsecond gap only spins the loop).
DUE_TOLERANCE_S = 1e-6
#: Period of ``bridge/status``, seconds.
STATUS_PERIOD_S = 1.0
BACKEND_NAMES = ("sim", "bebop", "mavlink")
#: What each backend's frame stamp is when its frames do not say (``Frame.stamp_kind``),
#: so what the bridge's frame -> command latency measures from: the simulator's capture,
#: the first packet's arrival of a real stream. (The bebop backend says, frame by frame.)
FRAME_STAMPS = {"sim": "capture", "bebop": "arrival", "mavlink": "arrival"}
#: The safety gate's own defaults, which the bridge's settings start from.
_LIMITS = SafetyLimits()


@dataclass(frozen=True)
class BridgeSettings(ServiceSettings):
    """Settings of the bridge.

    Attributes
    ----------
    backend : str
        ``sim`` (default), ``bebop`` or ``mavlink`` (``BACKEND_NAMES``).
    scenario, seed : str, int
        The simulated trial (sim backend).
    video_latency_ms : float or None
        Sim backend: the video's mean capture-to-availability latency in place of the
        scenario's, its jitter and losses kept (None: the scenario's).
    pad : str
        Pad profile name or YAML file drawn by the simulator.
    fps : float
        Camera rate of the simulator.
    color : bool
        Simulated frames in BGR instead of grey.
    pcmd_hz : float
        Rate at which PCMDs are sent (the Bebop's 20 Hz).
    watchdog_s, max_speed_xy_mps, max_vz_mps, max_yaw_rate_radps, require_ibvs
        The safety gate (``SafetyLimits``).
    stats_file : str
        Where to write the JSON summary at exit (empty: nowhere).
    ip, discovery_port : str, int
        Address of the Bebop and its ARSDK3 discovery TCP port (bebop backend;
        the drone's own by default, ``arsdk.discovery.BEBOP_DEFAULT_IP`` and
        ``DEFAULT_DISCOVERY_PORT``).
    camera_info : str
        Camera-info YAML (ROS ``camera_info`` layout, ``helipad calibrate`` writes one)
        to publish on ``camera/info`` instead of the backend's built-in camera (empty:
        the built-in one). See ``apply_camera_info``.
    mavlink_connect, mavlink_mode, camera, system_id : str, str, str, int
        The mavlink backend (``services.bebop_bridge.mavlink``): the link (``udp:``,
        ``udpin:``, ``tcp:`` or a serial device), ``velocity`` or ``target``, the camera
        source (``rtp://HOST:PORT``, ``rtsp://...``, ``/dev/videoN``) and the vehicle's
        system id (0: the first autopilot heard).
    mount_offset_m : tuple of 3 floats
        The camera's centre in body FLU, metres: where LANDING_TARGET (mavlink
        ``target`` mode) puts the pad relative to the vehicle's centre. The same name
        and default as the servo's (``helipad.servo_settings.ServoSettings``), so one
        top-level ``mount_offset_m`` or ``HELIPAD_MOUNT_OFFSET_M`` sets both.
    """

    backend: str = "sim"
    scenario: str = DEFAULT_SCENARIO
    seed: int = 0
    video_latency_ms: float | None = None
    pad: str = DEFAULT_PAD
    fps: float = 30.0
    color: bool = False
    pcmd_hz: float = 20.0
    watchdog_s: float = _LIMITS.watchdog_s
    max_speed_xy_mps: float = _LIMITS.max_speed_xy_mps
    max_vz_mps: float = _LIMITS.max_vz_mps
    max_yaw_rate_radps: float = _LIMITS.max_yaw_rate_radps
    require_ibvs: bool = _LIMITS.require_ibvs
    stats_file: str = ""
    ip: str = BEBOP_DEFAULT_IP
    discovery_port: int = DEFAULT_DISCOVERY_PORT
    camera_info: str = ""
    mavlink_connect: str = DEFAULT_CONNECT
    mavlink_mode: str = DEFAULT_MODE
    camera: str = DEFAULT_CAMERA
    system_id: int = DEFAULT_SYSTEM_ID
    mount_offset_m: tuple[float, ...] = BEBOP2_MOUNT.offset_m

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend not in BACKEND_NAMES:
            raise ValueError(f"backend: must be sim, bebop or mavlink, got {self.backend!r}")
        if self.backend == "mavlink":
            self.mavlink_options()  # validates the link, mode and camera
        if not self.ip.strip() or any(c.isspace() for c in self.ip):
            raise ValueError(f"ip: must be a host name or address, got {self.ip!r}")
        if not 1 <= self.discovery_port <= 65535:
            raise ValueError(f"discovery_port: must be in [1, 65535], got {self.discovery_port}")
        if self.video_latency_ms is not None and not 0 <= self.video_latency_ms <= 2000:
            raise ValueError(f"video_latency_ms: must be in [0, 2000], got {self.video_latency_ms}")
        if not 1 <= self.pcmd_hz <= 100:
            raise ValueError(f"pcmd_hz: must be in [1, 100], got {self.pcmd_hz}")
        self.limits()  # validates the safety values

    def mavlink_options(self) -> Any:
        from services.bebop_bridge.mavlink import MavlinkOptions

        return MavlinkOptions(
            connect=self.mavlink_connect,
            mode=self.mavlink_mode,
            camera=self.camera,
            system_id=self.system_id,
            color=self.color,
            mount_offset_m=tuple(float(v) for v in self.mount_offset_m),
        )

    def limits(self) -> SafetyLimits:
        return SafetyLimits(
            self.max_speed_xy_mps,
            self.max_vz_mps,
            self.max_yaw_rate_radps,
            self.watchdog_s,
            require_ibvs=self.require_ibvs,
        )


def latency_summary(samples_ms: list[float]) -> dict[str, float | int | None]:
    """p50/p95/p99 (milliseconds) and the count of ``samples_ms``; None when empty."""
    return {**percentiles(samples_ms, (50, 95, 99), ndigits=3), "n": len(samples_ms)}


def make_backend(settings: BridgeSettings, camera: CameraModel | None = None) -> Backend:
    """The backend ``settings.backend`` names (the simulator renders through ``camera``).

    Raises
    ------
    ValueError
        For a bad scenario or pad.
    """
    if settings.backend == "sim":
        from services.bebop_bridge.sim import SimBackend
        from services.padfile import load_pad

        return SimBackend(
            load_pad(settings.pad),
            settings.scenario,
            settings.seed,
            fps=settings.fps,
            color=settings.color,
            camera=BEBOP2 if camera is None else camera.stream,
            video_latency_ms=settings.video_latency_ms,
        )
    if settings.backend == "mavlink":
        from services.bebop_bridge.mavlink import MavlinkBackend
        from services.padfile import load_pad

        mavlink_backend: Backend = MavlinkBackend(
            settings.mavlink_options(), pad=load_pad(settings.pad)
        )
        return mavlink_backend
    from services.bebop_bridge.bebop import BebopBackend

    return BebopBackend(settings)


def apply_camera_info(backend: Backend, camera: CameraModel, name: str) -> Rectifier | None:
    """Make ``backend`` publish ``camera`` on ``camera/info``; the rectifier its frames need.

    ``camera/info`` carries the rectified (pinhole) camera, ``camera.stream``. The
    simulator renders through it directly (its frames are rectified already); a real
    camera's frames with distortion are rectified by the bridge before publishing.
    """
    backend.camera = camera.stream
    backend.camera_id = name
    if not camera.distorted or backend.name == "sim":
        return None
    from helipad.calibrate import Rectifier  # OpenCV, only when frames need it

    return Rectifier(camera)


class Bridge:
    """The bridge over one node and one backend (tested with the in-memory node): the
    commands' ``on_*`` handlers and a periodic ``tick`` under the shared runner.

    With a ``camera`` (a camera-info file), frames of another size are dropped (a
    calibration of another stream must not be used silently; logged once per size)
    and frames are rectified when ``rectifier`` is given (``apply_camera_info``).
    """

    IO = service_io(SERVICE)

    def __init__(
        self,
        node: Node,
        settings: BridgeSettings,
        backend: Backend,
        camera: CameraModel | None = None,
        rectifier: Rectifier | None = None,
    ) -> None:
        self.node, self.settings, self.backend = node, settings, backend
        self.camera, self.rectifier = camera, rectifier
        self.frames_wrong_size = 0
        self._wrong_sizes: set[tuple[int, int]] = set()
        self.gate = SafetyGate(settings.limits())
        self.loop = VelocityLoop()
        self.latency_ms: list[float] = []
        self.latency_available_ms: list[float] = []
        #: Publishing instant (backend clock) and stamp kind of the last frames, by stamp.
        self._published_ns: collections.OrderedDict[int, tuple[int, str]] = (
            collections.OrderedDict()
        )
        #: Latency samples by the kind of their frame's stamp ("other": no frame kept).
        self.latency_stamps: dict[str, int] = {"capture": 0, "arrival": 0, "other": 0}
        #: Frames published by the kind of their stamp.
        self.frame_stamps: dict[str, int] = {"capture": 0, "arrival": 0}
        self.frames_published = 0
        self.flying_state = "unknown"
        self.connected = False
        self.last_command = ("none", 0, False)  # (name, sender's stamp_ns, carried out)
        self._speed_b: NDArray[np.float64] | None = None
        self._ibvs_changed = False
        self._pub_video = node.publisher("camera/video", CameraVideo)
        self._pub_image = node.publisher("camera/image", CameraImage)
        self._pub_info = node.publisher("camera/info", CameraInfo)
        self._pub_alt = node.publisher("altitude", Altitude)
        self._pub_state = node.publisher("state", VehicleState)
        self._pub_truth = node.publisher("sim/truth", SimTruth)
        self._pub_status = node.publisher("bridge/status", BridgeStatus)
        self._ibvs = node.watch_alive("ibvs")
        # Backends that fly a velocity themselves (mavlink) or feed the tracker's pad to
        # the autopilot (mavlink target mode) say so with these methods.
        self._send_velocity = getattr(backend, "send_velocity", None)
        self._on_track = getattr(backend, "on_track", None)
        self._received: list[Any] = []  # this turn's operator commands, carried out by tick
        self._tracks: list[Track] = []
        self._next_pcmd = self._next_state = self._next_info = self._next_status = 0.0
        self._last_state = ""

    def run(self) -> None:
        """Start the backend, serve until the node stops, stop the backend, write the stats."""
        serve(self.node, self, self.IO)

    def inputs(self) -> tuple[str, ...]:
        """The commands, and the tracker's pad when the backend feeds it to the autopilot."""
        names = tuple(i.name for i in self.IO.inputs if i.name != "track")
        return (*names, "track") if self._on_track is not None else names

    def start(self) -> None:
        """Start the backend; everything is due at once."""
        self.backend.start()
        now = self.node.now_s()
        self._next_pcmd = self._next_state = self._next_info = self._next_status = now

    def close(self) -> None:
        """Stop the backend and write the final figures."""
        try:
            self.backend.stop()
        finally:
            self._finish()

    def tick(self, now: float) -> float:
        """One turn after this turn's input: operator commands, telemetry out, a PCMD when
        due, state, status and camera info when due. Returns the seconds to wait."""
        if self._commands():
            self._next_status = now  # acknowledge operator commands at once
        if self._on_track is not None:
            for track in self._tracks:
                self._on_track(track)
        self._tracks.clear()
        period_s = 1.0 / self.settings.pcmd_hz
        telemetry = self.backend.poll()
        self._publish(telemetry)
        if now >= self._next_pcmd - DUE_TOLERANCE_S:
            self._send_pcmd(now, period_s)
            self._next_pcmd = max(self._next_pcmd + period_s, now)
        if telemetry.flying_state != self._last_state or now >= self._next_state:
            self._pub_state.put(self._state(telemetry))
            if telemetry.flying_state != self._last_state:
                self._next_status = now
            self._last_state = telemetry.flying_state
            self._next_state = now + 0.5
        if now >= self._next_status - DUE_TOLERANCE_S:
            self._pub_status.put(self.status(now))
            self._next_status = now + STATUS_PERIOD_S
        if now >= self._next_info:
            stamp = self.backend.clock_ns()
            self._pub_info.put(
                CameraInfo.from_intrinsics(self.backend.camera, stamp, self.backend.camera_id)
            )
            self._next_info = now + 1.0
        return min(self._next_pcmd - now, self._next_frame_in_s(), 0.05)

    # -- inputs ------------------------------------------------------------------------

    def on_cmd_velocity(self, cmd: VelocityCommand) -> None:
        """Judge a velocity command at once (before this turn's other commands)."""
        self.gate.on_ibvs_alive(self._ibvs.alive)
        if self.gate.on_velocity(cmd, self.node.now_s()) is None:
            if not self.gate.holding:
                self.node.log.warning(
                    "velocity command dropped (seq %d): %s", cmd.seq, self._last_reject()
                )
            return
        if len(self.latency_ms) < MAX_LATENCY_SAMPLES:
            now_ns = self.backend.clock_ns()
            self.latency_ms.append((now_ns - cmd.stamp_ns) * 1e-6)
            published = self._published_ns.get(cmd.stamp_ns)
            if published is None:
                self.latency_stamps["other"] += 1
            else:
                self.latency_available_ms.append((now_ns - published[0]) * 1e-6)
                self.latency_stamps[published[1]] += 1

    def _queue_command(self, msg: Any) -> None:
        """An operator command: carried out by this turn's ``tick``, in sending order."""
        self._received.append(msg)

    on_cmd_takeoff = on_cmd_hover = on_cmd_resume = on_cmd_land = _queue_command
    on_cmd_emergency = _queue_command

    def on_track(self, track: Track) -> None:
        self._tracks.append(track)

    def _commands(self) -> bool:
        """Carry out this turn's operator commands in the order they were sent; True if any."""
        self.gate.on_ibvs_alive(self._ibvs.alive)
        handlers: dict[type, tuple[str, Callable[[Any], bool]]] = {
            TakeoffCommand: ("takeoff", self._takeoff),
            HoverCommand: ("hover", self._hover),
            ResumeCommand: ("resume", self._resume),
            LandCommand: ("land", self._land),
            EmergencyCommand: ("emergency", self._emergency),
        }
        received, self._received = self._received, []
        # Stable sort: in the order the senders issued them (ties keep the order above).
        for msg in sorted(received, key=lambda m: m.stamp_ns):
            name, handle = handlers[type(msg)]
            self.node.log.info("%s: %s", name, msg.reason)
            try:
                done = handle(msg)
            except Exception:  # a backend failing a manoeuvre must not end the bridge
                self.node.log.exception("%s failed", name)
                done = False
            self.last_command = (name, msg.stamp_ns, done)
        return bool(received)

    def _takeoff(self, msg: TakeoffCommand) -> bool:
        if not self.gate.may_take_off():
            self.node.log.warning("take-off refused: emergency latched (send cmd/resume first)")
            return False
        self.node.log.info("take-off")
        self.gate.reset()
        self.loop.reset()
        self.backend.takeoff()
        return True

    def _hover(self, msg: HoverCommand) -> bool:
        self.gate.on_hover()
        self.loop.reset()
        return True

    def _resume(self, msg: ResumeCommand) -> bool:
        self.gate.on_resume()
        self.loop.reset()
        resume = getattr(self.backend, "resume", None)  # mavlink: end its override latch
        if callable(resume):
            resume()
        return True

    def _land(self, msg: LandCommand) -> bool:
        # Land always wins: carried out during a hold or an emergency latch too.
        self.gate.reset()
        self.loop.reset()
        self.backend.land()
        return True

    def _emergency(self, msg: EmergencyCommand) -> bool:
        # Always carried out. DANGER: a real Bebop's motors stop and it falls.
        self.node.log.warning("EMERGENCY: cutting the motors (%s)", msg.reason)
        self.gate.on_emergency()
        self.loop.reset()
        self.backend.emergency()
        return True

    def _last_reject(self) -> str:
        reasons = self.gate.counters.reasons
        return ", ".join(f"{k} x{v}" for k, v in sorted(reasons.items()))

    def _send_pcmd(self, now_s: float, period_s: float) -> None:
        if self.flying_state not in AIRBORNE:
            return
        v = self.gate.command(now_s)
        if self._send_velocity is not None:  # the autopilot runs its own velocity loop
            self._send_velocity(v)
            return
        if v is None:
            self.loop.reset()
            self.backend.send_pcmd(HOVER)
            return
        self.backend.send_pcmd(self.loop.update(v, self._speed_b, period_s))

    # -- outputs -----------------------------------------------------------------------

    def _publish(self, tel: Telemetry) -> None:
        self.flying_state = tel.flying_state
        self.connected = tel.connected
        if tel.speed_body_mps is not None:
            self._speed_b = tel.speed_body_mps
        for alt in tel.altitudes:
            self._pub_alt.put(Altitude(alt.stamp_ns, alt.seq, alt.z_m, alt.source))
        for unit in tel.video if self.rectifier is None else ():
            self._pub_video.put(
                CameraVideo(
                    unit.stamp_ns, unit.seq, "h264", unit.keyframe, unit.encoding, unit.data
                )
            )
        for frame in tel.frames:
            image = self._camera_frame(frame.image)
            if image is None:
                continue
            self._pub_image.put(CameraImage.from_array(image, frame.stamp_ns, frame.seq))
            self.frames_published += 1
            kind = frame.stamp_kind or FRAME_STAMPS.get(self.backend.name, "arrival")
            self.frame_stamps[kind] = self.frame_stamps.get(kind, 0) + 1
            self._published_ns[frame.stamp_ns] = (self.backend.clock_ns(), kind)
            if len(self._published_ns) > PUBLISHED_KEPT:
                self._published_ns.popitem(last=False)
        for truth in tel.truth:
            self._pub_truth.put(truth)

    def _camera_frame(self, image: NDArray[np.uint8]) -> NDArray[np.uint8] | None:
        """The frame as published (rectified if need be); None if the camera info does not
        fit it."""
        if self.camera is None:
            return image
        h, w = image.shape[:2]
        cam = self.camera.intrinsics
        if (w, h) != (cam.width_px, cam.height_px):
            self.frames_wrong_size += 1
            if (w, h) not in self._wrong_sizes:
                self._wrong_sizes.add((w, h))
                self.node.log.error(
                    "frames are %dx%d, the camera info %s says %dx%d: "
                    "frames of this size are dropped",
                    w,
                    h,
                    self.settings.camera_info,
                    cam.width_px,
                    cam.height_px,
                )
            return None
        return image if self.rectifier is None else self.rectifier(image)

    def _state(self, tel: Telemetry) -> VehicleState:
        return VehicleState(
            self.backend.clock_ns(),
            tel.flying_state,
            tel.battery_pct,
            self.backend.name,
            tel.connected,
        )

    def _next_frame_in_s(self) -> float:
        due = getattr(self.backend, "next_frame_in_s", None)
        return float(due()) if callable(due) else 0.01

    def status(self, now_s: float) -> BridgeStatus:
        """The ``bridge/status`` message as of now (wall time ``now_s`` for the watchdog)."""
        c = self.gate.counters
        state, reason = self.gate.peek(now_s)
        lat = latency_summary(self.latency_ms)
        render = _render_ms(self.backend)
        name, stamp_ns, done = self.last_command
        undecodable = sum(v.undecodable for v in self.node.counters().values())
        return BridgeStatus(
            stamp_ns=self.backend.clock_ns(),
            backend=self.backend.name,
            connected=self.connected,
            flying_state=self.flying_state,
            safety_state=state,
            hover_reason=reason,
            latency_p50_ms=float(lat["p50"] or 0.0),
            latency_p95_ms=float(lat["p95"] or 0.0),
            latency_p99_ms=float(lat["p99"] or 0.0),
            latency_count=int(lat["n"] or 0),
            render_p50_ms=render[0],
            render_p95_ms=render[1],
            frames_published=self.frames_published,
            frames_skipped=int(getattr(self.backend, "frames_skipped", 0)),
            commands_accepted=c.accepted,
            commands_rejected=c.rejected,
            commands_clamped=c.clamped,
            commands_held=c.held,
            watchdog_trips=c.watchdog_trips,
            ibvs_lost=c.ibvs_lost,
            undecodable=undecodable,
            last_command=name,
            last_command_stamp_ns=stamp_ns,
            last_command_accepted=done,
        )

    def latency_from(self) -> str:
        """What the latency samples' frame stamps are: ``capture``, ``arrival`` or ``mixed``
        (the backend's kind before any sample on a known frame)."""
        kinds = [k for k in ("capture", "arrival") if self.latency_stamps.get(k)]
        if len(kinds) == 1:
            return kinds[0]
        return "mixed" if kinds else FRAME_STAMPS.get(self.backend.name, "arrival")

    def stats(self) -> dict[str, Any]:
        """The bridge's summary: latency, frames, what the safety gate did, bad input."""
        c = self.gate.counters
        undecodable = {k: v.undecodable for k, v in self.node.counters().items() if v.undecodable}
        render = _render_ms(self.backend)
        clock_stats = getattr(self.backend, "clock_stats", None)
        return {
            "latency_ms": latency_summary(self.latency_ms),
            "latency_from": self.latency_from(),
            "latency_stamps": dict(self.latency_stamps),
            "frame_stamps": dict(self.frame_stamps),
            "clock_sync": clock_stats() if callable(clock_stats) else None,
            "latency_available_ms": latency_summary(self.latency_available_ms),
            "render_ms": {"p50": render[0], "p95": render[1]},
            "frames_published": self.frames_published,
            "frames_skipped": int(getattr(self.backend, "frames_skipped", 0)),
            "frames_lost": int(getattr(self.backend, "frames_lost", 0)),  # the video link's
            "pcmds_lost": int(getattr(self.backend, "pcmds_lost", 0)),  # the command link's
            "frames_wrong_size": self.frames_wrong_size,
            "commands_accepted": c.accepted,
            "commands_clamped": c.clamped,
            "commands_rejected": c.rejected,
            "commands_held": c.held,
            "watchdog_trips": c.watchdog_trips,
            "ibvs_lost": c.ibvs_lost,
            "hover_requests": c.hover_requests,
            "resumes": c.resumes,
            "emergencies": c.emergencies,
            "takeoffs_refused": c.takeoffs_refused,
            "undecodable": undecodable,
            "flying_state": self.flying_state,
            "safety_state": self.gate.peek(self.node.now_s())[0],
        }

    def _finish(self) -> None:
        try:
            self._pub_status.put(self.status(self.node.now_s()))  # the final figures
        except Exception as exc:  # the session may already be closing
            self.node.log.debug("final bridge/status not sent: %s", exc)
        stats = self.stats()
        self.node.log.info("bridge summary: %s", json.dumps(stats, sort_keys=True))
        if self.settings.stats_file:
            path = Path(self.settings.stats_file)
            tmp = path.with_suffix(path.suffix + ".tmp")
            tmp.write_text(json.dumps(stats, sort_keys=True, allow_nan=False), encoding="utf-8")
            tmp.replace(path)  # atomic: a reader never sees half a file


def _render_ms(backend: Backend) -> tuple[float, float]:
    """p50 and p95 of the backend's recent render times, ms (0, 0 if it renders nothing)."""
    p50, p95 = percentiles(list(getattr(backend, "render_ms", ()) or ()), ndigits=3).values()
    return p50 or 0.0, p95 or 0.0


def run(node: Node, settings: BridgeSettings) -> None:
    """The service logic: build the backend and run the bridge until stopped."""
    if not settings.camera_info:
        Bridge(node, settings, make_backend(settings)).run()
        return
    from services.camerainfo import CameraInfoError, load_camera_info
    from services.common.runner import ServiceStartError

    try:
        camera, name = load_camera_info(settings.camera_info)
    except CameraInfoError as exc:  # one line for the user, no traceback
        raise ServiceStartError(str(exc)) from None
    backend = make_backend(settings, camera)
    rectifier = apply_camera_info(backend, camera, name)
    node.log.info(
        "camera info %s: %s %dx%d fx %.3f fy %.3f cx %.3f cy %.3f%s",
        settings.camera_info,
        name,
        camera.stream.width_px,
        camera.stream.height_px,
        camera.stream.fx_px,
        camera.stream.fy_px,
        camera.stream.cx_px,
        camera.stream.cy_px,
        ", frames rectified" if rectifier else "",
    )
    Bridge(node, settings, backend, camera, rectifier).run()
