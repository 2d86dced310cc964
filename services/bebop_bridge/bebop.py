"""The ``bebop`` backend: a real Parrot Bebop 2 (or ``helipad fake-bebop``) over ARSDK3.

``BebopBackend`` adapts ``services.bebop_bridge.arsdk.client.BebopClient`` (commands,
telemetry, the 20 Hz PCMD link) and ``services.bebop_bridge.video.VideoReceiver`` (the
H.264/RTP stream) to the bridge's ``Backend`` interface, with the same semantics as the
``sim`` backend, so the rest of the system cannot tell them apart (docs/architecture.md §1.2):

* ``start()``: open the video port, handshake (telling the drone that port), camera
  straight down, video on, the piloting limits that 100 % of a PCMD means (the SAME
  ``PcmdLimits`` the bridge's velocity -> PCMD map assumes, ``helipad.pcmd``), then ask
  for every state. A limit the drone does not acknowledge aborts the start: with the
  wrong max tilt every PCMD would mean another speed.
* ``poll()``: the client's events, in arrival order, become telemetry: ``AltitudeChanged``
  -> ``AltitudeReading`` (see *Altitude*), ``SpeedChanged`` (NED) rotated into body FLU
  with the latest ``AttitudeChanged`` yaw, ``FlyingStateChanged`` -> the schema's
  flying states, ``BatteryStateChanged`` -> percent; camera frames as decoded, stamped
  with their capture time (see *Frame stamps*), and every access unit the decoder was
  handed (``Telemetry.video``),
  so a recording can keep the H.264 stream and replay decode the same frames: one
  decoder for the backend's life (a reconnection's stream starts at an IDR), a frame
  numbered by the unit it came from (a unit that makes no frame leaves a gap).
* ``send_pcmd(p)``: hands the value to the client. The client's link thread is the one
  pacer on the wire (a fixed 20 Hz schedule that sends the latest value, hover once it
  is 0.5 s old), so the bridge's own 20 Hz loop does not add its scheduling jitter to
  the wire rate; a value waits at most one period (50 ms) before it leaves.

Clock: as in the sim backend, ``clock_ns()`` is the wall clock read once (at
construction) advanced by ``time.monotonic_ns()``; the client's event stamps and the
video's arrival stamps are taken with it, so frame stamps, altitude stamps and the
bridge's latency ``clock_ns() - cmd.stamp_ns`` share one clock.

Frame stamps: the stream's RTCP (the control ports of the handshake) relates the
drone's clock to ours (``services.bebop_bridge.rtcp``: sender reports, the min-round-
trip clock-delta filter), so a frame's RTP timestamp becomes its capture time on
``clock_ns()``, the video link's latency (encode, Wi-Fi) in its age. Until the clock
is synced, or with a drone that sends no RTCP, a frame is stamped at the arrival of its
first packet instead; ``Frame.stamp_kind`` says which, the change is logged once, and
``stamp_counts``/``clock_stats()`` tell the bridge's summary. Stamps only go forward:
a frame whose capture stamp is not after the last one delivered (the frames in flight
when arrival stamps give way to capture stamps) is dropped, counted in
``frames_stamp_back``.

Altitude: the Bebop reports ``AltitudeChanged`` in metres above the take-off point (0 on
the ground). The sim backend reports the camera's height above the pad plane, which is
``gear_height_m`` (0.05 m) when standing. To keep the two alike, this backend reports
``AltitudeChanged + camera_height_landed_m``: the camera's height above the take-off
plane, which is the pad's plane when the drone takes off beside the pad (the IBVS uses
it as the depth Z of the 12 points, paper section 5). Source ``"fused"`` (sonar and
barometer, fused on board).

Connection loss: the client notices ~1 s of silence, stops sending PCMD (the Bebop then
hovers on its own: it does NOT land), refuses new PCMDs and retries the handshake. The
backend reports ``connected=False`` and keeps the last known flying state. After a
reconnection it re-sends its setup (camera, video, limits) and, on top of the client's
own reset, sends hover until a camera frame that arrived after the reconnection has
been delivered: no command computed from images older than the outage reaches the
drone.
"""

from __future__ import annotations

import collections
import ipaddress
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.h264 import H264Decoder
from helipad.pcmd import HOVER, Pcmd, PcmdLimits
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk.client import (
    BebopClient,
    ClientConfig,
    Connected,
    ConnectionLost,
    StampedEvent,
)
from services.bebop_bridge.arsdk.discovery import (
    BEBOP_DEFAULT_IP,
    DEFAULT_DISCOVERY_PORT,
    DiscoveryError,
    DiscoveryReply,
)
from services.bebop_bridge.arsdk.frames import Delivery
from services.bebop_bridge.backend import AltitudeReading, Frame, Telemetry, VideoUnit
from services.bebop_bridge.video import AccessUnit, VideoFrame, VideoReceiver

log = logging.getLogger(__name__)

#: ARSDK flying states -> ``schemas.messages.FLYING_STATES``. The three the schema has no
#: word for are mapped to what the drone is doing: ramping its motors and waiting for a
#: hand launch are a take-off; an emergency landing (low battery, fault) is a landing.
FLYING_STATES: dict[cmds.FlyingState, str] = {
    cmds.FlyingState.LANDED: "landed",
    cmds.FlyingState.TAKINGOFF: "takingoff",
    cmds.FlyingState.HOVERING: "hovering",
    cmds.FlyingState.FLYING: "flying",
    cmds.FlyingState.LANDING: "landing",
    cmds.FlyingState.EMERGENCY: "emergency",
    cmds.FlyingState.USERTAKEOFF: "takingoff",
    cmds.FlyingState.MOTOR_RAMPING: "takingoff",
    cmds.FlyingState.EMERGENCY_LANDING: "landing",
}
ALTITUDE_SOURCE = "fused"
#: Frame rate of the Bebop 2's stream (docs/architecture.md §3.2).
STREAM_FPS = 30
#: Frames kept between two polls; an older one is dropped (counted in ``frames_skipped``).
FRAME_QUEUE = 4
#: Access units kept between two polls (10 s of stream); beyond, the oldest is dropped
#: (counted in ``video_units_dropped``: a recording then lacks it).
UNIT_QUEUE = 300
#: Longest wait at start for the video's RTCP clock sync, seconds.
CLOCK_SYNC_WAIT_S = 1.0
#: Frames kept in ``stamp_log`` (a minute at 30 fps).
STAMP_LOG = 1800
#: Times each setup command is sent at start before giving up (each with retransmissions).
SETUP_ATTEMPTS = 3
#: ``Camera.OrientationV2`` tilt of a nadir camera (what ``BebopClient.camera_down`` asks).
CAMERA_DOWN_DEG = -90.0


@dataclass(frozen=True)
class BebopOptions:
    """How to reach the drone and what to set on it.

    Attributes
    ----------
    ip : str
        The drone (default a Bebop 2 on its own Wi-Fi, ``arsdk.discovery.BEBOP_DEFAULT_IP``;
        the fake: 127.0.0.1).
    discovery_port : int
        TCP port of the ARSDK3 handshake (``arsdk.discovery.DEFAULT_DISCOVERY_PORT``).
    limits : PcmdLimits
        Max tilt, vertical speed and rotation speed set on the drone at start: what
        100 % of a PCMD means. Must equal the limits of the bridge's velocity -> PCMD
        map (``helipad.pcmd.VelocityMapParams().limits``, the Bebop 2's factory values).
    camera_height_landed_m : float
        Camera height above the ground when standing, added to ``AltitudeChanged``
        (see the module docstring); 0.05 m as the simulator's ``gear_height_m``.
    color : bool
        Decode BGR frames instead of mono8.
    handshake_timeout_s : float
        Wait for the drone's handshake reply.
    setup_timeout_s : float
        Wait for the acknowledgement of each setup command at start.
    loss_timeout_s : float
        Silence after which the link counts as lost (the client's loss timeout).
    reconnect_interval_s : float
        Pause between two reconnection attempts.
    """

    ip: str = BEBOP_DEFAULT_IP
    discovery_port: int = DEFAULT_DISCOVERY_PORT
    limits: PcmdLimits = field(default_factory=PcmdLimits)
    camera_height_landed_m: float = 0.05
    color: bool = False
    handshake_timeout_s: float = 3.0
    setup_timeout_s: float = 2.0
    loss_timeout_s: float = 1.0
    reconnect_interval_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.ip:
            raise ValueError("ip: must name the drone, got an empty string")
        if not 0 < self.discovery_port < 65536:
            raise ValueError(f"discovery_port: must be in [1, 65535], got {self.discovery_port}")
        if not 0 <= self.camera_height_landed_m < 1:
            raise ValueError(
                f"camera_height_landed_m: must be in [0, 1), got {self.camera_height_landed_m}"
            )
        for name in (
            "handshake_timeout_s",
            "setup_timeout_s",
            "loss_timeout_s",
            "reconnect_interval_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be positive, got {value}")


class _BridgeLike(Protocol):
    """What the backend needs of the bridge's settings (``BridgeSettings``)."""

    @property
    def color(self) -> bool: ...


def options_from_settings(settings: _BridgeLike) -> BebopOptions:
    """``BebopOptions`` from the bridge's settings.

    Reads ``ip`` and ``discovery_port`` (``--ip``, ``--discovery-port`` of the bridge)
    when the settings have them, else the Bebop 2's own address; ``color`` always.
    """
    ip = getattr(settings, "ip", BEBOP_DEFAULT_IP) or BEBOP_DEFAULT_IP
    port = int(getattr(settings, "discovery_port", DEFAULT_DISCOVERY_PORT))
    return BebopOptions(ip=str(ip), discovery_port=port, color=bool(settings.color))


def _local_bind_host(ip: str) -> str:
    """Where to listen for the drone: loopback for a loopback drone, else every interface."""
    try:
        loopback = ipaddress.ip_address(socket.gethostbyname(ip)).is_loopback
    except (OSError, ValueError):
        loopback = False
    return "127.0.0.1" if loopback else "0.0.0.0"


class BebopBackend:
    """A Bebop 2 behind the ``Backend`` interface (see the module docstring).

    Parameters
    ----------
    settings : BebopOptions or the bridge's settings
        Bridge settings are turned into options by ``options_from_settings``.
    monotonic_ns, epoch_ns : callable
        The clocks ``clock_ns`` is built from (see the module docstring).
    """

    name = "bebop"
    camera_id = "bebop2"

    def __init__(
        self,
        settings: BebopOptions | _BridgeLike,
        *,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        epoch_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        opts = settings if isinstance(settings, BebopOptions) else options_from_settings(settings)
        self.options = opts
        self.camera: CameraIntrinsics = BEBOP2
        self._monotonic_ns = monotonic_ns
        self._anchor_ns = epoch_ns()
        self._mono0_ns = monotonic_ns()
        self._bind_host = _local_bind_host(opts.ip)
        self._client: BebopClient | None = None
        self._video: VideoReceiver | None = None
        self._frames: collections.deque[tuple[int, VideoFrame, int, str]] = collections.deque()
        self._units: collections.deque[VideoUnit] = collections.deque()
        self._frames_lock = threading.Lock()
        self._unit_seq = 0
        self._decoder: H264Decoder | None = None
        self._encoding = "bgr8" if opts.color else "mono8"
        self._alt_seq = 0
        self._flying_state = "unknown"
        self._battery_pct = 100.0
        self._yaw_ned_rad: float | None = None
        self._hold_since_ns: int | None = None
        self._last_frame_ns: int | None = None
        #: The drone's reports of its settings (``SettingEvent.name`` -> current value).
        self.drone_settings: dict[str, float] = {}
        #: The camera tilt the drone reports (degrees, -90 = straight down), None before.
        self.camera_tilt_deg: float | None = None
        self.frames_skipped = 0
        self.frames_stamp_back = 0
        #: Frames delivered per stamp kind (``"capture"``, ``"arrival"``).
        self.stamp_counts: dict[str, int] = {"capture": 0, "arrival": 0}
        #: The last delivered frames: (RTP timestamp, stamp_ns, stamp kind), oldest first.
        self.stamp_log: collections.deque[tuple[int, int, str]] = collections.deque(
            maxlen=STAMP_LOG
        )
        self._stamp_kind: str | None = None
        self._video_clock_stats: dict[str, object] = {}
        self._last_stamp_ns: int | None = None
        self.video_units_dropped = 0
        self.pcmd_refused = 0
        self.pcmd_held = 0
        self.reconnects = 0
        self.losses = 0

    # -- Backend ----------------------------------------------------------------------

    def start(self) -> None:
        """Open the video port, connect, set the drone up.

        Raises
        ------
        ConnectionError
            If the drone does not answer the handshake or does not acknowledge a setup
            command (nothing is left open).
        """
        opts = self.options
        self._decoder = H264Decoder(color=opts.color)
        self._video = self._open_video(0, 0)
        self._client = BebopClient(
            ClientConfig(
                host=opts.ip,
                discovery_port=opts.discovery_port,
                bind_host=self._bind_host,
                video_stream_port=self._video.port,
                video_control_port=self._video.control_port,
                handshake_timeout_s=opts.handshake_timeout_s,
                loss_timeout_s=opts.loss_timeout_s,
                reconnect_interval_s=opts.reconnect_interval_s,
            ),
            clock_ns=self.clock_ns,
        )
        try:
            self._set_control_peer(self._client.connect())
            failed = self._setup(wait=True)
            if failed:
                raise ConnectionError(
                    f"bebop at {opts.ip}: no acknowledgement of {', '.join(failed)}"
                )
        except (DiscoveryError, ConnectionError) as exc:
            self.stop()
            raise ConnectionError(
                f"bebop: cannot connect to {opts.ip}:{opts.discovery_port}: {exc}"
            ) from exc
        log.info(
            "bebop at %s: connected, camera down, video on, limits %s",
            opts.ip,
            _limits_text(opts.limits),
        )
        self._wait_clock_sync()

    def _wait_clock_sync(self) -> None:
        """Give the RTCP clock sync a moment, so the first frames already carry capture
        stamps (a drone that sends no RTCP costs this wait once, at start)."""
        video = self._video
        deadline_ns = self._monotonic_ns() + round(CLOCK_SYNC_WAIT_S * 1e9)
        while video is not None and not video.clock_synced:
            if self._monotonic_ns() >= deadline_ns:
                log.warning(
                    "bebop: no RTCP clock sync after %.1f s; frames stamped at arrival "
                    "until it comes",
                    CLOCK_SYNC_WAIT_S,
                )
                return
            time.sleep(0.01)

    def stop(self) -> None:
        """Hover, close the link and the video port; idempotent."""
        client, video = self._client, self._video
        self._client = self._video = None
        if client is not None:
            client.hover()  # the last values on the wire are a hover, then PCMD stops
            log.info("bebop link at stop: %s", asdict(client.stats()))
            client.close()
        if video is not None:
            self._video_clock_stats = video.clock_stats()  # the summary is written after
            video.close()

    def clock_ns(self) -> int:
        return self._anchor_ns + (self._monotonic_ns() - self._mono0_ns)

    def poll(self) -> Telemetry:
        client = self._require_client()
        out = Telemetry()
        for stamped in client.drain_events():
            self._on_event(stamped, out)
        with self._frames_lock:
            frames = list(self._frames)
            self._frames.clear()
            out.video = list(self._units)
            self._units.clear()
        for seq, vf, stamp_ns, kind in frames:
            # The hold ends with a frame that arrived after the reconnection.
            if self._hold_since_ns is not None and vf.first_arrival_ns > self._hold_since_ns:
                log.info("bebop: first frame since the reconnection; PCMDs pass again")
                self._hold_since_ns = None
            out.frames.append(Frame(seq, stamp_ns, vf.image, kind))
        out.flying_state = self._flying_state
        out.battery_pct = self._battery_pct
        out.connected = client.connected
        return out

    def next_frame_in_s(self) -> float:
        """Seconds until the next frame should be decoded (the bridge waits that long)."""
        if self._last_frame_ns is None:
            return 0.01
        due_s = (self._last_frame_ns + round(1e9 / STREAM_FPS) - self.clock_ns()) * 1e-9
        # Overdue (stream stalled or late): poll at 100 Hz rather than spin.
        return due_s if due_s > 0 else 0.01

    def send_pcmd(self, pcmd: Pcmd) -> None:
        client = self._require_client()
        if self._hold_since_ns is not None and pcmd != HOVER:
            self.pcmd_held += 1
            pcmd = HOVER
        if not client.set_pcmd(pcmd.flag, pcmd.roll, pcmd.pitch, pcmd.yaw, pcmd.gaz):
            self.pcmd_refused += 1  # link down: the drone hovers on its own

    def takeoff(self) -> None:
        self._fire("take-off", self._require_client().takeoff)

    def land(self) -> None:
        self._fire("landing", self._require_client().land)

    def emergency(self) -> None:
        client = self._require_client()
        if not client.connected:
            log.error(
                "bebop: EMERGENCY NOT SENT, link down; retry with `helipad bebop "
                "emergency --ip %s`",
                self.options.ip,
            )
            return
        client.emergency()  # retried until acknowledged (emergency buffer)
        log.warning("bebop: emergency sent (motors cut)")

    # -- what tests and the bridge's summary read --------------------------------------

    @property
    def client(self) -> BebopClient | None:
        """The ARSDK3 client while started (its ``stats()`` count bad datagrams, losses...)."""
        return self._client

    def clock_stats(self) -> dict[str, object]:
        """The video's RTCP clock sync (synced, offset, round trip) and the stamp kinds."""
        video = self._video
        stats = dict(self._video_clock_stats if video is None else video.clock_stats())
        stats.update(stamps=dict(self.stamp_counts), frames_stamp_back=self.frames_stamp_back)
        return stats

    @property
    def holding_hover(self) -> bool:
        """True after a reconnection until a fresh frame has been delivered."""
        return self._hold_since_ns is not None

    # -- internals ---------------------------------------------------------------------

    def _require_client(self) -> BebopClient:
        if self._client is None:
            raise RuntimeError("the bebop backend is not started")
        return self._client

    def _open_video(self, port: int, control_port: int) -> VideoReceiver:
        return VideoReceiver(
            port,
            host=self._bind_host,
            clock_ns=self.clock_ns,
            on_unit=self._on_unit,
            decoder=self._decoder,
            control_port=control_port,
        )

    def _set_control_peer(self, reply: DiscoveryReply) -> None:
        if self._video is None:
            return
        if reply.control_port is None:
            log.warning("bebop: no RTCP control port in the handshake; frames keep arrival stamps")
            return
        self._video.set_control_peer(self.options.ip, reply.control_port)

    def _stamp(self, unit: AccessUnit, frame: VideoFrame | None) -> tuple[int, str]:
        """The stamp of a unit's frame and its kind (capture when known); logs a change."""
        if frame is not None and frame.capture_ns is not None:
            stamp_ns, kind = frame.capture_ns, "capture"
        else:
            stamp_ns, kind = unit.first_arrival_ns, "arrival"
        if frame is not None and kind != self._stamp_kind:
            if kind == "capture":
                sync = self._video.clock_stats() if self._video is not None else {}
                log.info(
                    "bebop: frame stamps are capture times (RTCP: drone clock %s ms from "
                    "ours, round trip %s ms)",
                    sync.get("clock_delta_ms"),
                    sync.get("rtt_ms"),
                )
            else:
                log.warning(
                    "bebop: frame stamps are arrival times (first packet), not capture: "
                    "the drone's clock is not synced (no RTCP yet)"
                )
            self._stamp_kind = kind
        return stamp_ns, kind

    def _on_unit(self, unit: AccessUnit, frame: VideoFrame | None) -> None:
        # Video thread: queue only (never block it). The frame takes its unit's number.
        stamp_ns, kind = self._stamp(unit, frame)
        with self._frames_lock:
            seq = self._unit_seq
            self._unit_seq += 1
            if len(self._units) >= UNIT_QUEUE:
                self._units.popleft()
                self.video_units_dropped += 1
            self._units.append(VideoUnit(seq, stamp_ns, unit.annexb, unit.has_idr, self._encoding))
            if frame is None:
                return
            if self._last_stamp_ns is not None and stamp_ns <= self._last_stamp_ns:
                self.frames_stamp_back += 1  # stamps only go forward (module docstring)
                return
            self._last_stamp_ns = stamp_ns
            self.stamp_counts[kind] += 1
            self.stamp_log.append((frame.rtp_timestamp, stamp_ns, kind))
            if len(self._frames) >= FRAME_QUEUE:
                self._frames.popleft()
                self.frames_skipped += 1
            self._frames.append((seq, frame, stamp_ns, kind))
            self._last_frame_ns = frame.decoded_ns

    def _setup(self, *, wait: bool) -> list[str]:
        """Camera down, video on, the PCMD limits, all states.

        Waiting: each command not acknowledged is sent again (``SETUP_ATTEMPTS`` in all,
        each with the client's own retransmissions); returns the names never acknowledged.
        """
        client = self._require_client()
        lim = self.options.limits
        steps: list[tuple[str, Callable[[], Delivery]]] = [
            ("camera down", client.camera_down),
            ("video on", lambda: client.video_enable(True)),
            ("max tilt", lambda: client.set_max_tilt(math.degrees(lim.max_tilt_rad))),
            (
                "max vertical speed",
                lambda: client.set_max_vertical_speed(lim.max_vertical_speed_mps),
            ),
            (
                "max rotation speed",
                lambda: client.set_max_rotation_speed(math.degrees(lim.max_yaw_rate_radps)),
            ),
            ("all states", client.request_all_states),
        ]
        for attempt in range(SETUP_ATTEMPTS if wait else 1):
            deliveries = [(name, send()) for name, send in steps]
            if not wait:
                return []
            timeout_s = self.options.setup_timeout_s
            steps = [
                (name, send)
                for (name, d), (_, send) in zip(deliveries, steps, strict=True)
                if not d.wait(timeout_s)
            ]
            if not steps:
                return []
            log.warning(
                "bebop setup: no acknowledgement of %s (attempt %d)",
                ", ".join(name for name, _ in steps),
                attempt + 1,
            )
        return [name for name, _ in steps]

    def _on_event(self, stamped: StampedEvent, out: Telemetry) -> None:
        ev = stamped.event
        if isinstance(ev, cmds.AltitudeEvent):
            z_m = max(0.0, ev.z_m) + self.options.camera_height_landed_m
            out.altitudes.append(
                AltitudeReading(self._alt_seq, stamped.stamp_ns, z_m, ALTITUDE_SOURCE)
            )
            self._alt_seq += 1
        elif isinstance(ev, cmds.AttitudeEvent):
            self._yaw_ned_rad = ev.yaw_rad
        elif isinstance(ev, cmds.SpeedEvent):
            if self._yaw_ned_rad is not None:  # no heading yet: no body-frame speed
                out.speed_body_mps = np.array(cmds.speed_body_flu(ev, self._yaw_ned_rad))
        elif isinstance(ev, cmds.FlyingStateEvent):
            state = FLYING_STATES[ev.state]
            if state != self._flying_state:
                log.info("bebop flying state: %s (%s)", state, ev.state.name)
            self._flying_state = state
        elif isinstance(ev, cmds.BatteryEvent):
            self._battery_pct = float(ev.percent)
        elif isinstance(ev, cmds.SettingEvent):
            self._on_setting(ev)
        elif isinstance(ev, cmds.OtherEvent) and ev.name == cmds.CAMERA_ORIENTATION_V2_CHANGED.name:
            self._on_camera_tilt(float(ev.args["tilt"]))
        elif isinstance(ev, cmds.VideoStateEvent) and ev.state is not cmds.VideoState.ENABLED:
            log.warning("bebop video stream: %s", ev.state.name.lower())
        elif isinstance(ev, ConnectionLost):
            self.losses += 1
            log.warning(
                "bebop link lost (%.1f s silent): the drone hovers on its own; reconnecting",
                ev.silence_s,
            )
        elif isinstance(ev, Connected) and ev.reconnect:
            self._on_reconnect(stamped.stamp_ns, ev.reply)

    def _on_setting(self, ev: cmds.SettingEvent) -> None:
        self.drone_settings[ev.name] = ev.current
        lim = self.options.limits
        asked = {
            "max_tilt_deg": math.degrees(lim.max_tilt_rad),
            "max_vertical_speed_mps": lim.max_vertical_speed_mps,
            "max_rotation_speed_dps": math.degrees(lim.max_yaw_rate_radps),
        }.get(ev.name)
        if asked is not None and not math.isclose(ev.current, asked, rel_tol=1e-3):
            log.warning(
                "bebop reports %s = %.3f, not the %.3f the PCMD mapping assumes",
                ev.name,
                ev.current,
                asked,
            )

    def _on_camera_tilt(self, tilt_deg: float) -> None:
        # The IBVS assumes a nadir camera (docs/architecture.md §3.2): warn if the drone clamps it
        if self.camera_tilt_deg != tilt_deg and abs(tilt_deg - CAMERA_DOWN_DEG) > 1.0:
            log.warning(
                "bebop camera tilt is %.1f deg, not %.0f: the camera is not looking straight down",
                tilt_deg,
                CAMERA_DOWN_DEG,
            )
        self.camera_tilt_deg = tilt_deg

    def _on_reconnect(self, stamp_ns: int, reply: DiscoveryReply) -> None:
        self.reconnects += 1
        self._hold_since_ns = stamp_ns
        log.warning("bebop link back: hovering until a new frame arrives")
        # A restarted drone restarts its RTP sequence numbers; a fresh receiver on the same
        # port takes the new stream at once instead of discarding it as late packets.
        if self._video is not None:
            port, control_port = self._video.port, self._video.control_port
            self._video.close()
            self._video = self._open_video(port, control_port)
            self._set_control_peer(reply)
        self._setup(wait=False)

    def _fire(self, what: str, send: Callable[[], object]) -> None:
        if not self._require_client().connected:
            log.error("bebop: %s not sent: link down", what)
            return
        send()
        log.info("bebop: %s sent", what)


def _limits_text(lim: PcmdLimits) -> str:
    return (
        f"tilt {math.degrees(lim.max_tilt_rad):.1f} deg, vertical "
        f"{lim.max_vertical_speed_mps:.2f} m/s, rotation "
        f"{math.degrees(lim.max_yaw_rate_radps):.0f} deg/s"
    )
