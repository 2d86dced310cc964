"""Starting and stopping local processes: a router on a free loopback port, services.

Shared by ``helipad up``, the benchmarks and the integration tests, so every one
of them starts a router the same way and never leaves a process behind.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from typing import IO

LOOPBACK = "127.0.0.1"
STANDBY_MODULE = "services.common.standby"
#: The line that releases a standby (``services.common.standby.GO``).
STANDBY_GO = b"go\n"


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port nobody listens on right now (chosen by the OS)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_udp_port(host: str = LOOPBACK) -> int:
    """A UDP port nobody is bound to right now (chosen by the OS): a free TCP port may be
    a UDP port in use (an RTP receiver, a MAVLink link)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_for_tcp(
    port: int,
    proc: subprocess.Popen[bytes] | None = None,
    timeout_s: float = 10.0,
    host: str = LOOPBACK,
) -> None:
    """Wait until ``host:port`` accepts TCP connections.

    Raises
    ------
    RuntimeError
        If ``proc`` exits first, or nothing listens within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"process exited with {proc.returncode} before listening on {port}")
        try:
            socket.create_connection((host, port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listens on {host}:{port} after {timeout_s} s")


def start_module(
    module: str,
    args: Sequence[str] = (),
    *,
    stderr: IO[bytes] | int | None = None,
    stdout: IO[bytes] | int | None = subprocess.DEVNULL,
    stdin: int | None = subprocess.DEVNULL,
    env: Mapping[str, str] | None = None,
    cwd: str | None = None,
) -> subprocess.Popen[bytes]:
    """Start ``python -m module args...`` with this interpreter."""
    return subprocess.Popen(
        [sys.executable, "-m", module, *args],
        stdin=stdin,
        stdout=stdout,
        stderr=stderr,
        env=dict(os.environ if env is None else env),
        cwd=cwd,
    )


def start_standby(
    module: str,
    args: Sequence[str] = (),
    *,
    stderr: IO[bytes] | int | None = None,
    env: Mapping[str, str] | None = None,
    cwd: str | None = None,
) -> subprocess.Popen[bytes]:
    """Start a warm standby of ``python -m module args...`` (``services.common.standby``).

    It imports everything and waits on a pipe; :func:`release_standby` makes it run.
    """
    return start_module(
        STANDBY_MODULE, [module, *args], stderr=stderr, stdin=subprocess.PIPE, env=env, cwd=cwd
    )


def release_standby(proc: subprocess.Popen[bytes]) -> bool:
    """Tell a standby to run its service; False if it had already exited (start one cold)."""
    if proc.poll() is not None or proc.stdin is None:
        return False
    try:
        proc.stdin.write(STANDBY_GO)
        proc.stdin.close()
    except OSError:  # it died between the poll and the write
        return False
    return True


def start_router(
    port: int | None = None,
    *,
    extra_args: Sequence[str] = (),
    stderr: IO[bytes] | int | None = None,
    env: Mapping[str, str] | None = None,
    timeout_s: float = 10.0,
) -> tuple[subprocess.Popen[bytes], str]:
    """Start ``python -m services.router`` on loopback and wait until it accepts.

    Returns the process and its endpoint (``tcp/127.0.0.1:PORT``).
    """
    port = free_tcp_port() if port is None else port
    endpoint = f"tcp/{LOOPBACK}:{port}"
    args = ["--listen", endpoint, "--no-multicast-scouting", *extra_args]
    # Zenoh's own log (TLS refusals, access-control decisions) goes to stdout: keep it too.
    stdout = subprocess.DEVNULL if stderr is None else stderr
    proc = start_module("services.router", args, stderr=stderr, stdout=stdout, env=env)
    try:
        wait_for_tcp(port, proc, timeout_s)
    except RuntimeError:
        stop_process(proc)
        raise
    return proc, endpoint


def client_args(endpoint: str) -> list[str]:
    """The Zenoh flags that make a service a client of the router at ``endpoint``."""
    return ["--mode", "client", "--connect", endpoint, "--no-multicast-scouting"]


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 3.0) -> tuple[int, bool]:
    """SIGTERM, wait ``timeout_s``, SIGKILL if needed.

    Returns ``(exit code, was_killed)``.
    A standby's pipe is closed first: it then exits by itself.
    """
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
            return proc.returncode, True
    return proc.returncode, False
