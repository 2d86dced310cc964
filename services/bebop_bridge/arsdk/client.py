"""``BebopClient``: the controller side of ARSDK3, as the bridge's backend uses it.

One UDP socket receives everything the drone sends (d2c); two threads run the
link:

* the receiver answers pings, acknowledges DATA_WITH_ACK frames, matches
  acknowledgements of our commands and turns events into typed messages
  (callback and queue);
* the link thread sends PCMD every 50 ms on the non-ack buffer (the latest
  command if it is fresh, otherwise hover: flag 0 and all zeros), resends
  unacknowledged commands after ``ack_timeout_s`` (bounded retries), declares
  the connection lost when nothing has arrived for ``loss_timeout_s``, and then
  reconnects with a fresh handshake.

Safety rules: after a loss the PCMD state is reset to hover and
``set_pcmd`` is refused until the new connection is up, so a command given
before the loss is never sent after reconnecting. The drone's own behaviour
when PCMD stops is to hover.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk import frames as fr
from services.bebop_bridge.arsdk.discovery import (
    BEBOP_DEFAULT_IP,
    DEFAULT_DISCOVERY_PORT,
    DiscoveryError,
    DiscoveryReply,
    discover,
)
from services.bebop_bridge.arsdk.frames import Delivery
from services.bebop_bridge.pacing import FixedRate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClientConfig:
    """Link parameters; defaults follow libARController where it has one.

    Attributes
    ----------
    host, discovery_port : str, int
        The drone (default a real Bebop 2's, from ``discovery``).
    d2c_port : int
        Local UDP port for drone -> controller frames; 0 picks a free one (it is
        told to the drone in the handshake).
    bind_host : str or None
        Local address to bind; None: 127.0.0.1 for a loopback drone, else all.
    video_stream_port, video_control_port : int or None
        Local RTP/RTCP ports asked of the drone for its H.264 stream.
    pcmd_period_s : float
        PCMD period, 0.05 s (20 Hz) as libARController sends it.
    pcmd_max_age_s : float
        A ``set_pcmd`` older than this is replaced by hover.
    ack_timeout_s, max_retries : float, int
        Retransmission of acknowledged commands.
    loss_timeout_s : float
        Nothing received for this long = connection lost. (libARNetworkAL uses
        5 s; the Bebop sends telemetry at ~5 Hz, so 1 s is already 5 reports.)
    reconnect, reconnect_interval_s : bool, float
        Whether and how often to retry the handshake after a loss.
    """

    host: str = BEBOP_DEFAULT_IP
    discovery_port: int = DEFAULT_DISCOVERY_PORT
    d2c_port: int = 0
    bind_host: str | None = None
    video_stream_port: int | None = None
    video_control_port: int | None = None
    controller_name: str = "helipad"
    pcmd_period_s: float = 0.05
    pcmd_max_age_s: float = 0.5
    ack_timeout_s: float = 0.15
    max_retries: int = 5
    loss_timeout_s: float = 1.0
    reconnect: bool = True
    reconnect_interval_s: float = 0.5
    handshake_timeout_s: float = 2.0
    event_queue_size: int = 512

    def __post_init__(self) -> None:
        for name in ("pcmd_period_s", "pcmd_max_age_s", "ack_timeout_s", "loss_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")


@dataclass(frozen=True)
class Connected:
    """The link is up (first connection or a reconnection)."""

    reply: DiscoveryReply
    reconnect: bool


@dataclass(frozen=True)
class ConnectionLost:
    """Nothing received for ``silence_s``; PCMD stopped, state reset to hover."""

    silence_s: float


ClientEvent = cmds.DroneEvent | Connected | ConnectionLost


@dataclass(frozen=True)
class StampedEvent:
    """An event and when its datagram arrived (``clock_ns`` of the client)."""

    stamp_ns: int
    event: ClientEvent


@dataclass(frozen=True)
class ClientStats:
    """Counters since the client was made."""

    datagrams_rx: int = 0
    frames_rx: int = 0
    datagrams_bad: int = 0
    bad_bytes: int = 0
    datagrams_foreign: int = 0
    payloads_unknown: int = 0
    duplicates: int = 0
    acks_rx: int = 0
    acks_tx: int = 0
    retransmits: int = 0
    commands_failed: int = 0
    pcmd_sent: int = 0
    pongs_tx: int = 0
    events: int = 0
    events_dropped: int = 0
    losses: int = 0
    reconnects: int = 0


@dataclass(frozen=True)
class DroneState:
    """The latest telemetry snapshot."""

    connected: bool = False
    flying_state: cmds.FlyingState | None = None
    altitude_m: float | None = None
    battery_percent: int | None = None
    attitude: cmds.AttitudeEvent | None = None
    speed: cmds.SpeedEvent | None = None


class PcmdSender:
    """The PCMD stream: the latest fresh value, else hover, at every instant of a fixed rate.

    The caller passes its time in (``set``, ``poll``) and ``send`` gets each encoded
    PCMD payload, so the schedule, the freshness rule and the payload's timestamp and
    sequence byte are tested on stepped time. Not thread-safe: the client holds its lock.

    Parameters
    ----------
    send : callable
        Takes one PCMD payload (the client frames and sends it on the non-ack buffer).
    period_s : float
        Time between two PCMDs (libARController: 50 ms).
    max_age_s : float
        A value set longer ago than this is replaced by hover.
    start_s : float
        The first PCMD is due at this instant.
    """

    def __init__(
        self, send: Callable[[bytes], None], period_s: float, max_age_s: float, start_s: float
    ) -> None:
        self._send = send
        self._schedule = FixedRate(period_s, start_s)
        self.max_age_s = max_age_s
        self._values: tuple[int, int, int, int, int] | None = None
        self._set_s = 0.0
        self._count = 0

    def set(self, values: tuple[int, int, int, int, int], now_s: float) -> None:
        """Send ``values`` (flag, roll, pitch, yaw, gaz) until they are ``max_age_s`` old."""
        self._values, self._set_s = values, now_s

    def hover(self) -> None:
        """Forget the value: hover (flag 0, all zeros) from the next PCMD on."""
        self._values = None

    def restart(self, now_s: float) -> None:
        """A PCMD is due at once, then every period (a new link, after a reconnection)."""
        self._schedule.restart(now_s)

    def poll(self, now_s: float) -> float:
        """Send the PCMD of this instant if it is due; return when the next one is due."""
        if self._schedule.due(now_s):
            fresh = self._values is not None and now_s - self._set_s <= self.max_age_s
            values = self._values if fresh and self._values is not None else (0, 0, 0, 0, 0)
            self._count = (self._count + 1) & 0xFF
            stamp = cmds.pcmd_timestamp_and_seq(int(now_s * 1000), self._count)
            self._send(cmds.pcmd(*values, stamp))
            self._schedule.advance(now_s)
        return self._schedule.next_s


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


class BebopClient:
    """The controller side of one Bebop 2 link. Thread-safe; use as a context manager.

    Parameters
    ----------
    config : ClientConfig
    on_event : callable, optional
        Called from the receiver thread with each ``ClientEvent``; it must not
        block. Events also go to a bounded queue read by ``get_event``.
    clock : callable
        Monotonic seconds, for timeouts.
    clock_ns : callable
        Nanoseconds, for the arrival stamps of events (``drain_events``).
    """

    def __init__(
        self,
        config: ClientConfig | None = None,
        *,
        on_event: Callable[[ClientEvent], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config or ClientConfig()
        self._on_event = on_event
        self._clock = clock
        self._clock_ns = clock_ns
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._events: queue.Queue[StampedEvent] = queue.Queue(self.config.event_queue_size)
        self._stats = ClientStats()
        self._state = DroneState()
        self._seq_out = fr.SequenceCounters()  # non-ack buffers (PCMD, pong)
        self._seq_in = fr.SequenceFilter()
        self._acked = fr.AckQueue(self._sendto, self.config.ack_timeout_s, clock)
        self._pcmd = PcmdSender(
            self._send_pcmd, self.config.pcmd_period_s, self.config.pcmd_max_age_s, clock()
        )
        self._c2d: tuple[str, int] | None = None
        self._reply: DiscoveryReply | None = None
        self._last_rx_s = 0.0
        self._next_attempt_s = 0.0
        self._all_states = threading.Event()
        self._sock: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._drone_ip = ""

    # --- lifecycle --------------------------------------------------------------------

    def connect(self) -> DiscoveryReply:
        """Bind, run the handshake, start the link threads.

        Raises
        ------
        DiscoveryError
            If the drone does not accept the connection.
        """
        with self._lock:
            if self._sock is None:
                self._open_socket()
        reply = self._handshake(reconnect=False)
        if not self._threads:
            self._threads = [
                threading.Thread(target=self._rx_loop, name="arsdk-rx", daemon=True),
                threading.Thread(target=self._link_loop, name="arsdk-link", daemon=True),
            ]
            for t in self._threads:
                t.start()
        return reply

    def _open_socket(self) -> None:
        cfg = self.config
        bind_host = cfg.bind_host
        if bind_host is None:
            bind_host = "127.0.0.1" if _is_loopback(cfg.host) else "0.0.0.0"
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((bind_host, cfg.d2c_port))
        sock.settimeout(0.1)
        self._sock = sock
        try:
            self._drone_ip = socket.gethostbyname(cfg.host)
        except OSError as exc:
            sock.close()
            self._sock = None
            raise DiscoveryError(f"cannot resolve {cfg.host}: {exc}") from exc

    @property
    def d2c_port(self) -> int:
        """The local UDP port the drone sends to (0 before ``connect``)."""
        return self._sock.getsockname()[1] if self._sock is not None else 0

    def _handshake(self, reconnect: bool) -> DiscoveryReply:
        cfg = self.config
        reply = discover(
            cfg.host,
            cfg.discovery_port,
            d2c_port=self.d2c_port,
            controller_name=cfg.controller_name,
            stream_port=cfg.video_stream_port,
            control_port=cfg.video_control_port,
            timeout_s=cfg.handshake_timeout_s,
        )
        if self._stop.is_set():
            raise DiscoveryError("the client is closing")
        with self._lock:
            # A fresh ARNetwork session: sequence numbers restart, nothing stale survives.
            self._seq_out.reset()
            self._seq_in.reset()
            self._acked.reset()
            self._pcmd.hover()
            self._c2d = (self._drone_ip, reply.c2d_port)
            self._reply = reply
            self._last_rx_s = self._clock()
            self._state = replace(self._state, connected=True)
            if reconnect:
                self._bump(reconnects=1)
        self._emit(Connected(reply, reconnect))
        log.info("connected to %s (c2d port %d)", cfg.host, reply.c2d_port)
        return reply

    def close(self) -> None:
        """Stop the threads and close the socket; idempotent."""
        self._stop.set()
        for t in self._threads:
            # The link thread may be inside a reconnect handshake: let it time out.
            t.join(timeout=self.config.handshake_timeout_s + 1.0)
        self._threads = []
        self._acked.reset()
        with self._lock:
            self._state = replace(self._state, connected=False)
            self._c2d = None
            if self._sock is not None:
                self._sock.close()
                self._sock = None

    def __enter__(self) -> BebopClient:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- what the backend calls ---------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._state.connected

    @property
    def state(self) -> DroneState:
        return self._state

    def stats(self) -> ClientStats:
        q = self._acked
        s = self._stats
        return replace(
            s,
            acks_rx=q.acked,
            retransmits=q.retransmits,
            commands_failed=s.commands_failed + q.failed,
        )

    def get_event(self, timeout_s: float | None = None) -> ClientEvent | None:
        """The next event, or None after ``timeout_s``."""
        try:
            return self._events.get(timeout=timeout_s).event
        except queue.Empty:
            return None

    def drain_events(self) -> list[StampedEvent]:
        """Every queued event with its arrival stamp, oldest first; never blocks.

        Use either this or ``get_event``: both take from the same queue.
        """
        out: list[StampedEvent] = []
        with contextlib.suppress(queue.Empty):
            while True:
                out.append(self._events.get_nowait())
        return out

    def set_pcmd(self, flag: int, roll: int, pitch: int, yaw: int, gaz: int) -> bool:
        """Set the PCMD the link thread sends from now on (percentages in [-100, 100]).

        Returns False (and keeps nothing) while disconnected.
        """
        cmds.pcmd(flag, roll, pitch, yaw, gaz, 0)  # validates, raises ValueError
        with self._lock:
            if not self._state.connected:
                return False
            self._pcmd.set((int(flag), int(roll), int(pitch), int(yaw), int(gaz)), self._clock())
        return True

    def hover(self) -> None:
        """Send hover (flag 0, all zeros) from now on."""
        with self._lock:
            self._pcmd.hover()

    def takeoff(self) -> Delivery:
        return self.send(cmds.TAKE_OFF)

    def land(self) -> Delivery:
        return self.send(cmds.LANDING)

    def emergency(self) -> Delivery:
        """Cut the motors. Sent on the emergency buffer, retried until acked (XML: RETRY)."""
        return self._send_acked(
            cmds.EMERGENCY.name, fr.C2D_EMERGENCY, cmds.encode(cmds.EMERGENCY), max_retries=None
        )

    def flat_trim(self) -> Delivery:
        return self.send(cmds.FLAT_TRIM)

    def set_max_tilt(self, deg: float) -> Delivery:
        return self.send(cmds.MAX_TILT, float(deg))

    def set_max_altitude(self, m: float) -> Delivery:
        return self.send(cmds.MAX_ALTITUDE, float(m))

    def set_max_vertical_speed(self, mps: float) -> Delivery:
        return self.send(cmds.MAX_VERTICAL_SPEED, float(mps))

    def set_max_rotation_speed(self, dps: float) -> Delivery:
        return self.send(cmds.MAX_ROTATION_SPEED, float(dps))

    def camera_down(self) -> Delivery:
        """Tilt the (digital) camera straight down: OrientationV2 tilt -90, pan 0."""
        return self.send(cmds.CAMERA_ORIENTATION_V2, -90.0, 0.0)

    def video_enable(self, enable: bool = True) -> Delivery:
        return self.send(cmds.VIDEO_ENABLE, 1 if enable else 0)

    def request_all_states(self) -> Delivery:
        """Ask for every state event; ``wait_all_states`` waits for AllStatesChanged."""
        self._all_states.clear()
        return self.send(cmds.ALL_STATES)

    def request_all_settings(self) -> Delivery:
        return self.send(cmds.ALL_SETTINGS)

    def wait_all_states(self, timeout_s: float) -> bool:
        return self._all_states.wait(timeout_s)

    def send(self, cmd: cmds.CommandDef, *args: object) -> Delivery:
        """Send any table command on the acknowledged buffer."""
        payload = cmds.encode(cmd, *args)
        return self._send_acked(cmd.name, fr.C2D_ACK, payload, self.config.max_retries)

    # --- acknowledged sending -----------------------------------------------------------

    def _send_acked(
        self, name: str, buffer_id: int, payload: bytes, max_retries: int | None
    ) -> Delivery:
        if not self._state.connected:
            self._bump(commands_failed=1)
            delivery = Delivery(name, buffer_id, payload, max_retries)
            delivery.finish(False)
            return delivery
        return self._acked.submit(buffer_id, payload, max_retries=max_retries, name=name)

    # --- threads ------------------------------------------------------------------------

    def _sendto(self, datagram: bytes) -> None:
        sock, c2d = self._sock, self._c2d
        if sock is None or c2d is None:
            return
        try:
            sock.sendto(datagram, c2d)
        except OSError as exc:  # e.g. ECONNREFUSED surfaced on loopback: loss handles it
            log.debug("send failed: %s", exc)

    def _link_loop(self) -> None:
        with self._lock:
            self._pcmd.restart(self._clock())
        while not self._stop.is_set():
            now = self._clock()
            if not self._state.connected:
                if self.config.reconnect and now >= self._next_attempt_s:
                    self._try_reconnect()
                    with self._lock:
                        self._pcmd.restart(self._clock())
                self._stop.wait(0.05)
                continue
            if now - self._last_rx_s > self.config.loss_timeout_s:
                self._lose(now - self._last_rx_s)
                continue
            with self._lock:
                next_pcmd = self._pcmd.poll(now)
            next_retx = self._acked.poll(now)
            wake = min(next_pcmd, next_retx, self._last_rx_s + self.config.loss_timeout_s)
            self._stop.wait(max(0.0, wake - self._clock()))

    def _send_pcmd(self, payload: bytes) -> None:
        with self._lock:
            seq = self._seq_out.next(fr.C2D_NONACK)
            self._sendto(fr.Frame(fr.FrameType.DATA, fr.C2D_NONACK, seq, payload).encode())
            self._bump(pcmd_sent=1)

    def _lose(self, silence_s: float) -> None:
        with self._lock:
            if not self._state.connected:
                return
            self._state = replace(self._state, connected=False)
            self._pcmd.hover()
            self._c2d = None
            self._bump(losses=1)
            self._next_attempt_s = self._clock() + self.config.reconnect_interval_s
        self._acked.reset()
        log.warning("connection to the drone lost (%.2f s without data)", silence_s)
        self._emit(ConnectionLost(silence_s))

    def _try_reconnect(self) -> None:
        try:
            self._handshake(reconnect=True)
        except DiscoveryError as exc:
            log.info("reconnect failed: %s", exc)
            self._next_attempt_s = self._clock() + self.config.reconnect_interval_s

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            sock = self._sock
            if sock is None:
                return
            try:
                data, peer = sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            self.handle_datagram(data, peer[0])

    def handle_datagram(self, data: bytes, peer_ip: str) -> None:
        """Process one datagram as received from ``peer_ip`` (the receiver thread's work)."""
        if peer_ip != self._drone_ip:
            self._bump(datagrams_foreign=1)
            return
        decoded = fr.decode_datagram(data)
        self._bump(
            datagrams_rx=1,
            frames_rx=len(decoded.frames),
            datagrams_bad=decoded.bad,
            bad_bytes=decoded.bad_bytes,
        )
        if not decoded.frames:
            return
        if self._state.connected:
            self._last_rx_s = self._clock()
        for frame in decoded.frames:
            self._handle_frame(frame)

    def _handle_frame(self, frame: fr.Frame) -> None:
        if frame.type is fr.FrameType.ACK:
            self._acked.on_ack(frame)
            return
        if frame.type is fr.FrameType.DATA_WITH_ACK:
            ack = fr.make_ack(frame)
            self._sendto(ack.encode())
            self._bump(acks_tx=1)
        if frame.buffer_id == fr.PING_BUFFER:
            with self._lock:
                seq = self._seq_out.next(fr.PONG_BUFFER)
            self._sendto(fr.Frame(fr.FrameType.DATA, fr.PONG_BUFFER, seq, frame.payload).encode())
            self._bump(pongs_tx=1)
            return
        if frame.buffer_id not in (fr.D2C_NONACK, fr.D2C_ACK):
            return
        with self._lock:
            new = self._seq_in.accept(frame)
        if not new:
            self._bump(duplicates=1)
            return
        decoded = cmds.decode(frame.payload)
        event = cmds.to_event(decoded)
        if event is None:
            self._bump(payloads_unknown=1)
            return
        self._apply(event)
        self._emit(event)

    def _apply(self, event: cmds.DroneEvent) -> None:
        with self._lock:
            s = self._state
            if isinstance(event, cmds.FlyingStateEvent):
                s = replace(s, flying_state=event.state)
            elif isinstance(event, cmds.AltitudeEvent):
                s = replace(s, altitude_m=event.z_m)
            elif isinstance(event, cmds.BatteryEvent):
                s = replace(s, battery_percent=event.percent)
            elif isinstance(event, cmds.AttitudeEvent):
                s = replace(s, attitude=event)
            elif isinstance(event, cmds.SpeedEvent):
                s = replace(s, speed=event)
            elif isinstance(event, cmds.AllStatesEndEvent):
                self._all_states.set()
            self._state = s

    def _emit(self, event: ClientEvent) -> None:
        self._bump(events=1)
        stamped = StampedEvent(self._clock_ns(), event)
        try:
            self._events.put_nowait(stamped)
        except queue.Full:
            # Keep the newest: drop the oldest event.
            with contextlib.suppress(queue.Empty):
                self._events.get_nowait()
            self._bump(events_dropped=1)
            with contextlib.suppress(queue.Full):
                self._events.put_nowait(stamped)
        if self._on_event is not None:
            try:
                self._on_event(event)
            except Exception:
                log.exception("on_event callback failed")

    def _bump(self, **deltas: int) -> None:
        with self._lock:
            s = self._stats
            self._stats = replace(s, **{k: getattr(s, k) + v for k, v in deltas.items()})
