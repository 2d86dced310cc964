"""Relays for the air/ground link that see every byte and add faults (TCP, and UDP for QUIC).

Used by the link tests and ``helipad bench faults`` / ``helipad bench link``. The air
router connects to the relay, the relay to the ground router. Each direction is
read by one thread, which keeps what it saw (up to a cap, for scanning) and puts each
chunk on a delay line, and written by another, which applies the faults set on the
relay at the time: a delay plus jitter per chunk (never reordering the stream), a
bandwidth cap, a stall (nothing forwarded until it ends), and a reset (every
connection closed with RST). The kernel here has no netem; this is the stand-in.

Loss on a TCP stream cannot be dropped bytes (the stream would be corrupt); it is what
TCP makes of a lost segment: that chunk, and everything behind it, arrives one
retransmission later (``Faults.retransmit_s``, Linux's 200 ms minimum RTO plus a round
trip). ``UdpRelay`` drops datagrams for real, and QUIC recovers them itself.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import random
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

CHUNK = 16384
#: TCP's segment payload on a 1500-byte MTU: the unit a radio loses.
MSS = 1448


@dataclass
class Faults:
    """What the relay does to the bytes now (changed by the test while it runs)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    rate_bps: float = 0.0  # 0: no cap
    stall_until: float = 0.0  # time.monotonic() until which nothing is forwarded
    loss: float = 0.0  # probability that a chunk (TCP) or datagram (UDP) is lost

    def retransmit_s(self) -> float:
        """What a lost TCP segment costs: the minimum RTO (200 ms) and a round trip."""
        return 0.2 + 2.0 * self.delay_s


@dataclass
class Seen:
    """Bytes seen by the relay in one direction (kept up to ``cap``)."""

    cap: int = 64 * 1024 * 1024
    total: int = 0
    data: bytearray = field(default_factory=bytearray)

    def add(self, chunk: bytes) -> None:
        self.total += len(chunk)
        if len(self.data) < self.cap:
            self.data += chunk[: self.cap - len(self.data)]


class LinkRelay:
    """Listen on a free loopback port, forward each connection to ``target_port``."""

    def __init__(self, target_port: int, *, seed: int = 0) -> None:
        self.target_port = target_port
        self.faults = Faults()
        self.up = Seen()  # air -> ground (client -> server)
        self.down = Seen()  # ground -> air
        self.connections = 0
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._socks: list[socket.socket] = []
        self._stop = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(("127.0.0.1", 0))
        self._listener.listen(8)
        self._listener.settimeout(0.1)
        self.port = int(self._listener.getsockname()[1])
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def __enter__(self) -> LinkRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self) -> None:
        """Close every open connection with a TCP RST (the routers must reconnect)."""
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            with contextlib.suppress(OSError):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                s.close()

    def close(self) -> None:
        self._stop.set()
        self.reset()
        with contextlib.suppress(OSError):
            self._listener.close()
        for t in self._threads:
            t.join(timeout=2)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                server = socket.create_connection(("127.0.0.1", self.target_port), timeout=2)
            except OSError:
                client.close()
                continue
            for s in (client, server):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                s.settimeout(None)
            with self._lock:
                self._socks += [client, server]
                self.connections += 1
            for src, dst, seen in ((client, server, self.up), (server, client, self.down)):
                t = threading.Thread(target=self._pump, args=(src, dst, seen), daemon=True)
                self._threads.append(t)
                t.start()

    def _pump(self, src: socket.socket, dst: socket.socket, seen: Seen) -> None:
        """Read ``src`` into a delay line; a writer thread sends each chunk when it is due."""
        line: collections.deque[tuple[float, bytes]] = collections.deque()
        ready = threading.Condition()
        done = threading.Event()
        writer = threading.Thread(target=self._write, args=(dst, line, ready, done), daemon=True)
        writer.start()
        try:
            while not self._stop.is_set():
                chunk = src.recv(CHUNK)
                if not chunk:
                    break
                seen.add(chunk)
                f = self.faults
                due = (
                    time.monotonic()
                    + f.delay_s
                    + (self._rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
                )
                # Lost if any of its segments is (each with probability ``loss``).
                segments = -(-len(chunk) // MSS)
                if f.loss and self._rng.random() < 1.0 - (1.0 - f.loss) ** segments:
                    due += f.retransmit_s()
                with ready:
                    # Jitter never reorders a TCP stream: a chunk is due no earlier than the last.
                    line.append((max(due, line[-1][0]) if line else due, chunk))
                    ready.notify()
        except OSError:
            pass
        finally:
            done.set()
            with ready:
                ready.notify()
            writer.join(timeout=5)
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def _write(
        self,
        dst: socket.socket,
        line: collections.deque[tuple[float, bytes]],
        ready: threading.Condition,
        done: threading.Event,
    ) -> None:
        next_free = 0.0  # the bandwidth cap: when the last chunk has "left the wire"
        try:
            while not self._stop.is_set():
                with ready:
                    while not line and not done.is_set():
                        ready.wait(0.05)
                    if not line:
                        return
                    due, chunk = line[0]
                f = self.faults
                now = time.monotonic()
                wait = max(due, f.stall_until, next_free) - now
                if wait > 0:
                    time.sleep(min(wait, 0.02))
                    continue
                with ready:
                    line.popleft()
                dst.sendall(chunk)
                if f.rate_bps > 0:
                    next_free = max(now, next_free) + 8.0 * len(chunk) / f.rate_bps
        except OSError:
            pass


class UdpRelay:
    """Forward UDP datagrams between one client and ``target_port``, with loss and delay.

    The first datagram's sender is the client; replies from the target go back to it.
    Each datagram is dropped with probability ``faults.loss``, else sent after
    ``faults.delay_s`` plus jitter (datagrams may reorder, as on a radio link).
    """

    def __init__(self, target_port: int, *, seed: int = 0) -> None:
        self.target = ("127.0.0.1", target_port)
        self.faults = Faults()
        self.sent = self.dropped = 0
        self._rng = random.Random(seed)
        self._stop = threading.Event()
        self._client: tuple[str, int] | None = None
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind(("127.0.0.1", 0))
        for sock in (self._front, self._back):
            sock.settimeout(0.1)
        self.port = int(self._front.getsockname()[1])
        self._line: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._ready = threading.Condition()
        self._count = 0
        self._threads = [
            threading.Thread(target=self._read, args=(self._front, True), daemon=True),
            threading.Thread(target=self._read, args=(self._back, False), daemon=True),
            threading.Thread(target=self._write, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        with self._ready:
            self._ready.notify()
        for t in self._threads:
            t.join(timeout=2)
        for sock in (self._front, self._back):
            with contextlib.suppress(OSError):
                sock.close()

    def _read(self, sock: socket.socket, from_client: bool) -> None:
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if from_client:
                self._client = addr
                out, dest = self._back, self.target
            elif self._client is None:
                continue
            else:
                out, dest = self._front, self._client
            f = self.faults
            if f.loss and self._rng.random() < f.loss:
                self.dropped += 1
                continue
            jitter = self._rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0
            due = time.monotonic() + f.delay_s + jitter
            with self._ready:
                self._count += 1
                heapq.heappush(self._line, (due, self._count, out, dest, data))
                self._ready.notify()

    def _write(self) -> None:
        while not self._stop.is_set():
            with self._ready:
                if not self._line:
                    self._ready.wait(0.05)
                    continue
                wait = self._line[0][0] - time.monotonic()
                if wait > 0:
                    self._ready.wait(min(wait, 0.01))
                    continue
                _, _, out, dest, data = heapq.heappop(self._line)
            with contextlib.suppress(OSError):
                out.sendto(data, dest)
                self.sent += 1


def find_in_clear(data: bytes, needles: tuple[bytes, ...]) -> dict[bytes, int]:
    """How often each needle occurs in ``data``."""
    return {n: data.count(n) for n in needles}
