"""ARNetworkAL frames: the UDP framing under every ARSDK3 command.

Wire format (Parrot libARNetworkAL, ``ARNETWORKAL_Frame.h`` and
``ARNETWORKAL_WifiNetwork.c`` PushFrame/PopFrame): one UDP datagram carries
one or more frames back to back, each

====== ====== ======================================================
offset size   field
====== ====== ======================================================
0      u8     type (``FrameType``)
1      u8     buffer id
2      u8     sequence number (per buffer and direction, wraps at 256)
3      u32 LE size of the whole frame, header included
7      ...    payload (``size - 7`` bytes)
====== ====== ======================================================

An acknowledgement for a frame received on buffer ``b`` travels on buffer
``b + 128`` with type ACK and a one-byte payload: the acknowledged sequence
number (libARNetwork ``ARNETWORK_Manager_IDOutputToIDAck``).

Decoding is strict: a frame whose header is truncated, whose size field is
smaller than the header or runs past the datagram, or whose type is unknown
makes the rest of its datagram unreadable (there is no resynchronisation
marker), so those bytes are dropped and counted, never raised.
"""

from __future__ import annotations

import struct
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

HEADER = struct.Struct("<BBBI")
HEADER_SIZE = HEADER.size  # 7 bytes
#: Largest frame we accept: libARNetworkAL's wifi buffer is 1500 bytes of data
#: per datagram in practice; 64 KiB bounds a UDP datagram anyway.
MAX_FRAME_SIZE = 65507


class FrameType(IntEnum):
    """``eARNETWORKAL_FRAME_TYPE`` (0 is "uninitialised" and never on the wire)."""

    ACK = 1
    DATA = 2
    DATA_LOW_LATENCY = 3
    DATA_WITH_ACK = 4


# Buffer ids of the Bebop's ARNetwork configuration (controller -> drone "c2d",
# drone -> controller "d2c"), as libARController sets them up for ARDrone3.
PING_BUFFER = 0  # d2c and c2d: ping, payload a timestamp to echo
PONG_BUFFER = 1  # the echo of a ping, same payload
C2D_NONACK = 10  # PCMD and other periodic commands
C2D_ACK = 11  # commands that must arrive (TakeOff, Landing, settings...)
C2D_EMERGENCY = 12  # Emergency only: high priority, retried until acked
D2C_NONACK = 127  # periodic telemetry (altitude, attitude, speed, battery)
D2C_ACK = 126  # state events that must arrive (flying state, AllStatesEnd...)
ACK_OFFSET = 128


def ack_buffer_id(buffer_id: int) -> int:
    """Buffer id on which frames received on ``buffer_id`` are acknowledged."""
    if not 0 <= buffer_id < ACK_OFFSET:
        raise ValueError(f"buffer_id must be in [0, 127], got {buffer_id}")
    return buffer_id + ACK_OFFSET


@dataclass(frozen=True)
class Frame:
    """One ARNetworkAL frame.

    Attributes
    ----------
    type : FrameType
    buffer_id : int
        0..255.
    seq : int
        0..255, per buffer and direction.
    payload : bytes
        Everything after the 7-byte header.
    """

    type: FrameType
    buffer_id: int
    seq: int
    payload: bytes = b""

    def __post_init__(self) -> None:
        if not isinstance(self.type, FrameType):
            raise ValueError(f"type must be a FrameType, got {self.type!r}")
        if not 0 <= self.buffer_id <= 255:
            raise ValueError(f"buffer_id must be in [0, 255], got {self.buffer_id}")
        if not 0 <= self.seq <= 255:
            raise ValueError(f"seq must be in [0, 255], got {self.seq}")
        if len(self.payload) + HEADER_SIZE > MAX_FRAME_SIZE:
            raise ValueError(f"payload too large: {len(self.payload)} bytes")

    def encode(self) -> bytes:
        """The frame's bytes on the wire."""
        return (
            HEADER.pack(int(self.type), self.buffer_id, self.seq, HEADER_SIZE + len(self.payload))
            + self.payload
        )


@dataclass(frozen=True)
class DecodedDatagram:
    """The frames read from one datagram and the bytes that could not be read.

    ``bad`` is 1 when the datagram (or its tail) was malformed, else 0;
    ``bad_bytes`` is how many bytes were dropped.
    """

    frames: tuple[Frame, ...] = field(default_factory=tuple)
    bad: int = 0
    bad_bytes: int = 0


def decode_datagram(data: bytes) -> DecodedDatagram:
    """Split one UDP datagram into frames, never raising on malformed input.

    Parameters
    ----------
    data : bytes
        The datagram as received.

    Returns
    -------
    DecodedDatagram
        The frames that parsed, in order, and whether a malformed tail was dropped.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"data must be bytes, got {type(data).__name__}")
    data = bytes(data)
    frames: list[Frame] = []
    offset = 0
    while offset < len(data):
        remaining = len(data) - offset
        if remaining < HEADER_SIZE:
            return DecodedDatagram(tuple(frames), 1, remaining)
        type_u8, buffer_id, seq, size = HEADER.unpack_from(data, offset)
        if size < HEADER_SIZE or size > remaining or type_u8 not in FrameType._value2member_map_:
            return DecodedDatagram(tuple(frames), 1, remaining)
        payload = data[offset + HEADER_SIZE : offset + size]
        frames.append(Frame(FrameType(type_u8), buffer_id, seq, payload))
        offset += size
    if not frames:
        # An empty datagram carries nothing readable: count it like a bad one.
        return DecodedDatagram((), 1, 0)
    return DecodedDatagram(tuple(frames))


def make_ack(frame: Frame) -> Frame:
    """The acknowledgement of a DATA_WITH_ACK frame (buffer id + 128, payload = seq)."""
    if frame.type is not FrameType.DATA_WITH_ACK:
        raise ValueError(f"only DATA_WITH_ACK frames are acknowledged, got {frame.type.name}")
    return Frame(FrameType.ACK, ack_buffer_id(frame.buffer_id), frame.seq, bytes([frame.seq]))


def acked_seq(frame: Frame) -> int | None:
    """The sequence number an ACK frame acknowledges, or None if it is malformed."""
    if frame.type is not FrameType.ACK or frame.buffer_id < ACK_OFFSET or len(frame.payload) < 1:
        return None
    return frame.payload[0]


class SequenceCounters:
    """Per-buffer outgoing sequence numbers (u8, wrapping). Not thread-safe on its own."""

    def __init__(self) -> None:
        self._next: dict[int, int] = {}

    def next(self, buffer_id: int) -> int:
        """Take the next sequence number of ``buffer_id``."""
        seq = self._next.get(buffer_id, 0)
        self._next[buffer_id] = (seq + 1) & 0xFF
        return seq

    def reset(self) -> None:
        """Start every buffer again at 0 (a new connection)."""
        self._next.clear()


def is_newer_seq(seq: int, last: int | None, window: int = 10) -> bool:
    """Whether ``seq`` is a new frame after ``last`` on one buffer.

    A retransmission repeats the last sequence number and is not new. As in
    libARNetwork's receiver, a jump backwards by more than ``window`` is taken
    as the sender having restarted, so it is accepted.
    """
    if last is None:
        return True
    diff = (seq - last) & 0xFF
    # diff in [256 - window, 255] is a late or repeated frame within the window.
    return diff != 0 and diff < 256 - window


class SequenceFilter:
    """Drops repeated and late frames per buffer (see ``is_newer_seq``). Not thread-safe."""

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def accept(self, frame: Frame) -> bool:
        """Whether ``frame`` is new on its buffer; remembers it if so."""
        if not is_newer_seq(frame.seq, self._last.get(frame.buffer_id)):
            return False
        self._last[frame.buffer_id] = frame.seq
        return True

    def reset(self) -> None:
        self._last.clear()


class Delivery:
    """A DATA_WITH_ACK frame in flight; ``wait()`` tells whether the peer acked it."""

    def __init__(self, name: str, buffer_id: int, payload: bytes, max_retries: int | None) -> None:
        self.name = name
        self.buffer_id = buffer_id
        self.payload = payload
        self.max_retries = max_retries
        self.seq = -1
        self.retries = 0
        self.deadline_s = 0.0
        self.datagram = b""
        self.acked = False
        self._done = threading.Event()

    def finish(self, acked: bool) -> None:
        self.acked = acked
        self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until acked or given up (or ``timeout_s``); True iff acknowledged."""
        self._done.wait(timeout_s)
        return self.acked

    def __repr__(self) -> str:
        return f"Delivery({self.name}, seq={self.seq}, retries={self.retries}, acked={self.acked})"


class AckQueue:
    """ARNetwork's acknowledged buffers: one frame in flight per buffer, resent until acked.

    As libARNetwork does, a buffer's next frame leaves only when the previous one
    was acknowledged or given up, so commands keep their order. A resend keeps
    its sequence number, so the receiver can drop the duplicate. Thread-safe.

    Parameters
    ----------
    send : callable
        Puts a datagram on the wire (never raises).
    ack_timeout_s : float
        Time to wait for an ack before resending.
    clock : callable
        Monotonic seconds.
    """

    def __init__(
        self, send: Callable[[bytes], None], ack_timeout_s: float, clock: Callable[[], float]
    ) -> None:
        if not ack_timeout_s > 0:
            raise ValueError(f"ack_timeout_s must be positive, got {ack_timeout_s!r}")
        self._send = send
        self._timeout_s = ack_timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._seqs = SequenceCounters()
        self._queues: dict[int, deque[Delivery]] = {}
        self.retransmits = 0
        self.failed = 0
        self.acked = 0

    def submit(
        self, buffer_id: int, payload: bytes, *, max_retries: int | None, name: str = ""
    ) -> Delivery:
        """Queue ``payload`` on ``buffer_id``; ``max_retries=None`` resends until acked."""
        delivery = Delivery(name, buffer_id, payload, max_retries)
        with self._lock:
            q = self._queues.setdefault(buffer_id, deque())
            q.append(delivery)
            if len(q) == 1:
                self._transmit_head(buffer_id)
        return delivery

    def _transmit_head(self, buffer_id: int) -> None:
        q = self._queues.get(buffer_id)
        if not q:
            return
        d = q[0]
        d.seq = self._seqs.next(buffer_id)
        d.datagram = Frame(FrameType.DATA_WITH_ACK, buffer_id, d.seq, d.payload).encode()
        d.deadline_s = self._clock() + self._timeout_s
        self._send(d.datagram)

    def on_ack(self, ack: Frame) -> bool:
        """Match an ACK frame; True if it acknowledged the frame in flight."""
        seq = acked_seq(ack)
        if seq is None:
            return False
        buffer_id = ack.buffer_id - ACK_OFFSET
        with self._lock:
            q = self._queues.get(buffer_id)
            if not q or q[0].seq != seq:
                return False
            q.popleft().finish(True)
            self.acked += 1
            self._transmit_head(buffer_id)
        return True

    def poll(self, now_s: float) -> float:
        """Resend or give up overdue frames; returns the next deadline (inf if none)."""
        next_deadline = float("inf")
        with self._lock:
            for buffer_id, q in self._queues.items():
                while q and q[0].deadline_s <= now_s:
                    d = q[0]
                    if d.max_retries is not None and d.retries >= d.max_retries:
                        q.popleft().finish(False)
                        self.failed += 1
                        self._transmit_head(buffer_id)
                        continue
                    d.retries += 1
                    d.deadline_s = now_s + self._timeout_s
                    self.retransmits += 1
                    self._send(d.datagram)
                if q:
                    next_deadline = min(next_deadline, q[0].deadline_s)
        return next_deadline

    def reset(self) -> None:
        """Give up everything in flight and restart the sequence numbers (new session)."""
        with self._lock:
            for q in self._queues.values():
                while q:
                    q.popleft().finish(False)
                    self.failed += 1
            self._queues.clear()
            self._seqs.reset()
