"""Fixtures for integration tests over real Zenoh: a router process, service processes,
an in-test Zenoh node, and one valid sample of every message type.

Everything runs on loopback with explicit ``tcp/127.0.0.1:PORT`` endpoints and
multicast scouting off (multicast does not work on loopback here). Every process
a test starts is stopped at teardown, and the fixture fails the test if one
refuses to die or was left running.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import pytest

from schemas import (
    MESSAGE_TYPES,
    Altitude,
    BridgeStatus,
    CameraImage,
    CameraInfo,
    Detection,
    EmergencyCommand,
    HoverCommand,
    IbvsStatus,
    LandCommand,
    Message,
    ResumeCommand,
    SearchFrame,
    SimTruth,
    TakeoffCommand,
    Track,
    VehicleState,
    VelocityCommand,
)
from schemas.messages import CameraVideo
from services.common.procs import (
    client_args,
    free_tcp_port,
    start_module,
    stop_process,
    wait_for_tcp,
)
from services.common.runner import ZenohNode
from services.common.zenoh_config import build_config

REPO = Path(__file__).resolve().parents[2]
STARTUP_TIMEOUT_S = 10.0


@dataclass
class Proc:
    """A process started by a test, with its stderr captured to a file."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    args: list[str] = field(default_factory=list)

    def log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def terminate(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, wait (SIGKILL after ``timeout_s``); returns the exit code."""
        code, _ = stop_process(self.popen, timeout_s)
        return code


class Processes:
    """Starts processes for one test and guarantees none survives it."""

    def __init__(self, tmp_path: Path) -> None:
        self._tmp = tmp_path
        self.procs: list[Proc] = []

    def start(self, name: str, args: list[str]) -> Proc:
        """Start ``python args...`` (args begin with ``-m module``), stderr to a log file."""
        if args[:1] != ["-m"] or len(args) < 2:
            raise ValueError(f"args: expected ['-m', module, ...], got {args!r}")
        log_path = self._tmp / f"{name}-{len(self.procs)}.log"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("ZENOH_CONFIG", None)
        env.pop("HELIPAD_SETTINGS", None)
        with open(log_path, "wb") as log:
            popen = start_module(args[1], args[2:], stderr=log, env=env, cwd=str(REPO))
        proc = Proc(name, popen, log_path, args)
        self.procs.append(proc)
        return proc

    def cleanup(self) -> list[str]:
        """Stop everything still running; return the names of those that had to be killed."""
        return [p.name for p in self.procs if stop_process(p.popen)[1]]


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(tmp_path)
    yield procs
    killed = procs.cleanup()
    ours = {p.popen.pid for p in procs.procs}
    leftovers = [c.pid for c in psutil.Process().children(recursive=True) if c.pid in ours]
    assert not killed, f"processes ignored SIGTERM and were killed: {killed}"
    assert not leftovers, f"processes left behind: {leftovers}"


@dataclass
class Router:
    """A running ``python -m services.router`` process."""

    proc: Proc
    port: int

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def client_args(self) -> list[str]:
        """Flags that make a service a client of this router."""
        return client_args(self.endpoint)


def start_router(processes: Processes, extra: list[str] | None = None) -> Router:
    port = free_tcp_port()
    args = ["-m", "services.router", "--listen", f"tcp/127.0.0.1:{port}", "--no-multicast-scouting"]
    proc = processes.start("router", args + (extra or []))
    wait_for_tcp(port, proc.popen, STARTUP_TIMEOUT_S)
    return Router(proc, port)


@pytest.fixture
def router(processes: Processes) -> Router:
    """A real router process listening on a free loopback port."""
    return start_router(processes)


@pytest.fixture
def open_node(router: Router) -> Iterator[Callable[..., ZenohNode]]:
    """Open in-test :class:`ZenohNode` clients of the router; all closed at teardown."""
    with contextlib.ExitStack() as stack:

        def open_(service: str = "tester", vehicle: str = "it") -> ZenohNode:
            config = build_config(
                mode="client", connect=[router.endpoint], multicast_scouting=False, env={}
            )
            return stack.enter_context(ZenohNode.open(service, vehicle, config))

        yield open_


def start_fake_bebop(processes: Processes, *extra: str) -> tuple[Proc, int]:
    """``python -m services.fake_bebop`` on a free discovery port, listening on return."""
    port = free_tcp_port()
    fake = processes.start(
        "fake-bebop", ["-m", "services.fake_bebop", "--discovery-port", str(port), *extra]
    )
    wait_for_tcp(port, fake.popen, 20.0)  # the drone is on before the bridge connects
    return fake, port


def up_bebop_args(port: int) -> list[str]:
    """``helipad up`` arguments that fly the fake Bebop listening on ``port``."""
    return ["up", "--backend", "bebop", "--ip", "127.0.0.1", "--discovery-port", str(port)]


def start_echo(processes: Processes, router: Router, vehicle: str, *extra: str) -> Proc:
    """Start ``python -m services.common.echo`` as a client of ``router``."""
    args = ["-m", "services.common.echo", *router.client_args(), "--vehicle", vehicle, *extra]
    return processes.start("echo", args)


def wait_until(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01) -> bool:
    """Poll ``predicate`` until true or ``timeout_s`` passes; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def sample_messages() -> dict[type[Message], Message]:
    """One valid, non-trivial instance of every message type (checked to cover them all)."""
    corners = tuple((100.0 + 3.5 * i, 200.0 - 2.25 * i) for i in range(12))
    pixels = bytes(range(256)) * (856 * 480 // 256) + bytes(856 * 480 % 256)
    samples: list[Message] = [
        CameraImage(
            stamp_ns=1_700_000_000_123_456_789,
            seq=42,
            width_px=856,
            height_px=480,
            encoding="mono8",
            data=pixels,
        ),
        CameraVideo(
            stamp_ns=1_700_000_000_123_456_789,
            seq=42,
            format="h264",
            keyframe=True,
            encoding="mono8",
            data=b"\x00\x00\x00\x01\x67\x42\x00\x1e" + bytes(range(64)),
        ),
        CameraInfo(
            stamp_ns=5,
            width_px=856,
            height_px=480,
            fx_px=537.292878,
            fy_px=527.000348,
            cx_px=427.331854,
            cy_px=240.226888,
            camera_id="sim",
        ),
        SearchFrame(
            stamp_ns=6,
            seq=43,
            width_px=428,
            height_px=240,
            source_width_px=856,
            source_height_px=480,
            format="jpeg",
            data=b"\xff\xd8" + bytes(range(200)) + b"\xff\xd9",
        ),
        Altitude(stamp_ns=7, seq=3, z_m=2.5, source="sim"),
        VehicleState(
            stamp_ns=8, flying_state="hovering", battery_pct=87.5, backend="sim", connected=True
        ),
        Detection(
            stamp_ns=9,
            seq=43,
            found=True,
            center_uv=(428.0, 240.5),
            radius_px=120.25,
            corners_uv=corners,
            diag_offset=0.01,
            centroid_offset=0.02,
            area_ratio=0.31,
            half_turn=False,
            detect_ms=12.5,
        ),
        Track(
            stamp_ns=10,
            seq=44,
            status="tracking",
            reason="area check passed",
            bbox_uv=(300.0, 120.0, 256.0, 240.0),
            corners_uv=corners,
            detection_seq=43,
        ),
        IbvsStatus(
            stamp_ns=10,
            seq=44,
            phase="servoing",
            error_norm=0.125,
            error_metric="l2_norm_normalised_xy",
            vx_mps=0.1,
            vy_mps=-0.05,
            vz_mps=-0.2,
            yaw_rate_radps=0.01,
            gain=0.5,
            z_m=2.5,
        ),
        VelocityCommand(
            stamp_ns=10, seq=44, vx_mps=0.1, vy_mps=-0.05, vz_mps=-0.2, yaw_rate_radps=0.01
        ),
        LandCommand(stamp_ns=11, reason="error below threshold"),
        TakeoffCommand(stamp_ns=12, reason="operator"),
        HoverCommand(stamp_ns=13, reason="track lost"),
        ResumeCommand(stamp_ns=15, reason="operator"),
        EmergencyCommand(stamp_ns=16, reason="operator"),
        BridgeStatus(
            stamp_ns=14,
            backend="sim",
            connected=True,
            flying_state="flying",
            safety_state="obeying",
            hover_reason="",
            latency_p50_ms=6.5,
            latency_p95_ms=9.0,
            latency_p99_ms=15.0,
            latency_count=300,
            render_p50_ms=6.0,
            render_p95_ms=7.5,
            frames_published=400,
            frames_skipped=2,
            commands_accepted=300,
            commands_rejected=0,
            commands_clamped=1,
            commands_held=0,
            watchdog_trips=0,
            ibvs_lost=0,
            undecodable=0,
            last_command="takeoff",
            last_command_stamp_ns=12,
            last_command_accepted=True,
        ),
        SimTruth(
            stamp_ns=10,
            seq=44,
            drone_x_m=0.3,
            drone_y_m=-0.2,
            drone_z_m=2.5,
            drone_roll_rad=0.01,
            drone_pitch_rad=-0.02,
            drone_yaw_rad=0.5,
            drone_vx_mps=0.1,
            drone_vy_mps=0.0,
            drone_vz_mps=-0.2,
            pad_x_m=0.0,
            pad_y_m=0.0,
            pad_yaw_rad=0.25,
        ),
    ]
    by_type = {type(m): m for m in samples}
    missing = [t.__name__ for t in MESSAGE_TYPES if t not in by_type]
    assert not missing, f"sample_messages() lacks a sample of {missing}"
    return by_type
