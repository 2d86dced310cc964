"""Starting the whole system as processes: routers, every service, liveliness, clean stop.

Used by ``helipad up``, ``helipad bench e2e`` and the integration tests, so all of them
start the system the same way (the command lines here are also what docker-compose runs)
and none leaves a process behind. Process plumbing (free ports, starting a module, a
router, SIGTERM-then-SIGKILL) is ``services.common.procs``.

One machine: one router, every service its client on loopback (scouting off). Split:
an air router (bridge, tracker, ibvs) and a ground router (detector, recorder) joined by
one link endpoint in mutual TLS (a throw-away CA per run unless given certificates);
``config/air-router.json5`` and ``config/ground-router.json5`` hold the default-deny
access control by certificate role and the downsampling rules that keep raw frames on
board. ``fly`` supervises the services: a crashed tracker, ibvs or detector is restarted
at once, a crash loop lands the drone in place (``Supervisor``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from helipad.pad import DEFAULT_PAD
from schemas import (
    BridgeStatus,
    HoverCommand,
    LandCommand,
    SimTruth,
    TakeoffCommand,
    Track,
    VehicleState,
    to_json_dict,
)
from schemas.io import AIR, GROUND, service_io
from schemas.io import SERVICES as SERVICE_TABLE
from schemas.keys import DEFAULT_VEHICLE
from services.bebop_bridge.service import BridgeSettings
from services.common.certs import files as cert_files
from services.common.certs import make_run_certs
from services.common.procs import (
    LOOPBACK,
    client_args,
    free_tcp_port,
    release_standby,
    start_module,
    start_standby,
    stop_process,
)
from services.common.procs import start_router as _start_router
from services.common.runner import ZenohNode, stop_on_signals
from services.common.standby import ready_line
from services.common.zenoh_config import TlsFiles, build_config

REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "config"
AIR_ROUTER_CONFIG = CONFIG_DIR / "air-router.json5"
GROUND_ROUTER_CONFIG = CONFIG_DIR / "ground-router.json5"

#: Services of the landing (those that publish; the recorder and the live view only
#: watch and are optional), by side of a split deployment, as the service table says.
AIR_SERVICES = tuple(r.name for r in SERVICE_TABLE if r.outputs and r.side == AIR)
GROUND_SERVICES = tuple(r.name for r in SERVICE_TABLE if r.outputs and r.side == GROUND)
SERVICES = (*AIR_SERVICES, *GROUND_SERVICES)
#: The landing services in the table's order: their start order.
START_ORDER = tuple(r.name for r in SERVICE_TABLE if r.name in SERVICES)
#: The bridge's own defaults, which a run starts from.
_BRIDGE = BridgeSettings()
#: What ``fly`` restarts when it crashes mid-flight. Not the bridge: it owns the vehicle,
#: and its crash is the drone's own failsafe (docs/flying-a-bebop.md).
RESTARTABLE = ("tracker", "ibvs", "detector")
#: A crash loop: this many exits of one service within the window lands the drone in place.
CRASH_LOOP_COUNT = 3
CRASH_LOOP_WINDOW_S = 30.0
#: How long a stopping recorder may take to write what it has received (its input never
#: drops; niced on a busy machine it can lag the run by many seconds).
RECORDER_STOP_S = 120.0


@dataclass(frozen=True)
class ServiceSpec:
    """How one service is started: ``python -m <module> <zenoh flags> <args>``."""

    name: str
    module: str
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class RunOptions:
    """What a landing run is made of (``helipad up`` flags)."""

    vehicle: str = DEFAULT_VEHICLE
    backend: str = _BRIDGE.backend
    scenario: str = _BRIDGE.scenario
    seed: int = _BRIDGE.seed
    #: Sim backend: the video's mean latency in place of the scenario's (None: its own).
    video_latency_ms: float | None = None
    pad: str = DEFAULT_PAD
    record: str | None = None
    #: The recorder's ``record_video`` (``raw`` or ``h264``).
    record_video: str = "raw"
    stats_file: str | None = None
    log_level: str = _BRIDGE.log_level
    #: The Bebop's address and discovery port (``--backend bebop`` only).
    ip: str = _BRIDGE.ip
    discovery_port: int = _BRIDGE.discovery_port
    #: The MAVLink link, mode, camera and system id (``--backend mavlink`` only).
    mavlink_connect: str = _BRIDGE.mavlink_connect
    mavlink_mode: str = _BRIDGE.mavlink_mode
    camera: str = _BRIDGE.camera
    system_id: int = _BRIDGE.system_id
    #: Loopback port of the router (of the air router when split); None: a free one.
    router_port: int | None = None
    #: WebSocket port of the live view (``services.viz``); None: no live view.
    viz_port: int | None = None
    #: Split only: the link in plain TCP, no authentication (``--insecure``).
    insecure: bool = False
    #: Split only: a directory with ``ca.pem`` and ``air``/``ground`` certificates and keys
    #: (``helipad certs``); None: a throw-away CA for the run.
    certs_dir: str | None = None
    #: Split only: the ground router's link port; None: a free one.
    link_port: int | None = None
    #: Camera-info YAML the bridge publishes on ``camera/info`` (None: its built-in camera).
    camera_info: str | None = None


def service_specs(opts: RunOptions) -> list[ServiceSpec]:
    """Every service of a run with its flags (Zenoh flags are added at start)."""
    common = ("--vehicle", opts.vehicle, "--log-level", opts.log_level)
    bridge = [
        *common,
        "--backend",
        opts.backend,
        "--scenario",
        opts.scenario,
        "--seed",
        str(opts.seed),
        "--pad",
        opts.pad,
    ]
    if opts.stats_file:
        bridge += ["--stats-file", opts.stats_file]
    if opts.video_latency_ms is not None:
        bridge += ["--video-latency-ms", f"{opts.video_latency_ms:g}"]
    if opts.backend == "bebop":
        bridge += ["--ip", opts.ip, "--discovery-port", str(opts.discovery_port)]
    if opts.camera_info:
        bridge += ["--camera-info", opts.camera_info]
    if opts.backend == "mavlink":
        bridge += [
            "--mavlink-connect",
            opts.mavlink_connect,
            "--mavlink-mode",
            opts.mavlink_mode,
            "--camera",
            opts.camera,
            "--system-id",
            str(opts.system_id),
        ]
    args: dict[str, tuple[str, ...]] = {name: (*common, "--pad", opts.pad) for name in SERVICES}
    args["bebop_bridge"] = tuple(bridge)
    # The recorder first (it hears everything the others say), the live view last.
    names = list(START_ORDER)
    if opts.record:
        names.insert(0, "recorder")
        args["recorder"] = (*common, "--output", opts.record, "--record-video", opts.record_video)
        if opts.backend == "bebop" and not opts.camera_info:  # its units carry every frame
            args["recorder"] += ("--camera-video",)  # (with camera info it may rectify: no units)
    if opts.viz_port is not None:
        names.append("viz")
        args["viz"] = (*common, "--port", str(opts.viz_port))
    return [ServiceSpec(name, service_io(name).module, args[name]) for name in names]


def is_ground(spec: ServiceSpec) -> bool:
    """Whether a service runs on the ground side of a split deployment."""
    return service_io(spec.name).side == GROUND


@dataclass
class Launched:
    """A process this stack started, its stderr in ``log_path``."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    argv: list[str] = field(default_factory=list)
    port: int | None = None
    #: The ``python -m`` module of a service (what a restart or a standby runs).
    module: str | None = None

    def log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")


class Stack:
    """Processes started together and stopped together (services first, routers last).

    Parameters
    ----------
    log_dir : Path
        Each process's stderr goes to ``<log_dir>/<name>.log``.
    env : mapping, optional
        Environment of the children (default: this one without ``ZENOH_CONFIG`` and
        ``HELIPAD_SETTINGS``, so a stray variable cannot change the run).
    """

    def __init__(self, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        base = dict(os.environ if env is None else env)
        base.pop("ZENOH_CONFIG", None)
        base.pop("HELIPAD_SETTINGS", None)
        base["PYTHONUNBUFFERED"] = "1"
        self.env = base
        self.routers: list[Launched] = []
        self.services: list[Launched] = []
        #: Warm standbys by service name (``keep_warm``): not services until released.
        self.standbys: dict[str, Launched] = {}
        #: Split: the link endpoint (the ground router's TLS, or --insecure TCP, listener).
        self.link: str | None = None
        #: Split over TLS: the directory of the run's certificates.
        self.certs_dir: Path | None = None
        self._logs: list[IO[bytes]] = []

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _log_file(self, name: str) -> tuple[Path, IO[bytes]]:
        path = self.log_dir / f"{name}.log"
        handle = open(path, "ab")  # noqa: SIM115 - closed in stop()
        self._logs.append(handle)
        return path, handle

    def start_router(
        self,
        name: str = "router",
        *,
        port: int | None = None,
        config: Path | None = None,
        connect: Sequence[str] = (),
        extra: Sequence[str] = (),
    ) -> str:
        """Start a router on a free loopback port; returns its endpoint."""
        args = list(extra)
        if config is not None:
            args += ["--config", str(config)]
        for endpoint in connect:
            args += ["--connect", endpoint]
        path, log = self._log_file(name)
        port = free_tcp_port() if port is None else port
        proc, endpoint = _start_router(port, extra_args=args, stderr=log, env=self.env)
        self.routers.append(Launched(name, proc, path, args, port))
        return endpoint

    def start_service(self, spec: ServiceSpec, endpoint: str) -> Launched:
        """Start one service as a client of the router at ``endpoint``."""
        argv = [*client_args(endpoint), *spec.args]
        path, log = self._log_file(spec.name)
        proc = start_module(spec.module, argv, stderr=log, env=self.env, cwd=str(REPO))
        launched = Launched(spec.name, proc, path, argv, module=spec.module)
        self.services.append(launched)
        return launched

    def find(self, name: str) -> Launched:
        """The newest process started under ``name``."""
        for p in reversed((*self.services, *self.routers)):
            if p.name == name:
                return p
        raise KeyError(name)

    def exited(self) -> list[Launched]:
        """Services that are no longer running."""
        return [p for p in self.services if p.popen.poll() is not None]

    def keep_warm(self, name: str) -> Launched:
        """Start a warm standby of service ``name`` (``services.common.standby``).

        It has the running service's command line, is imported and idle, holds no
        session; ``restart`` releases it. One per service: a live one is kept.
        """
        current = self.standbys.get(name)
        if current is not None and current.popen.poll() is None:
            return current
        running = self.find(name)
        if running.module is None:
            raise RuntimeError(f"cannot keep {name} warm: unknown command line")
        path, log = self._log_file(name)
        proc = start_standby(running.module, running.argv, stderr=log, env=self.env, cwd=str(REPO))
        standby = Launched(name, proc, path, running.argv, module=running.module)
        self.standbys[name] = standby
        return standby

    def standby_ready(self, name: str) -> bool:
        """Whether ``name``'s standby is imported and waiting (False: none, or still importing)."""
        standby = self.standbys.get(name)
        if standby is None or standby.module is None or standby.popen.poll() is not None:
            return False
        return ready_line(standby.module, standby.popen.pid) in standby.log()

    def restart(self, old: Launched) -> tuple[Launched, bool]:
        """Start ``old`` again with the same command line; it replaces ``old`` in the stack.

        Its warm standby is released when there is a live one (then a new standby is
        started for the next crash); otherwise a new process is started cold. Returns the
        new process and whether it was a standby.
        """
        if old.module is None:
            raise RuntimeError(f"cannot restart {old.name}: unknown command line")
        standby = self.standbys.pop(old.name, None)
        warm = standby is not None and release_standby(standby.popen)
        if standby is not None and warm:
            new = standby
        else:
            if standby is not None:
                stop_process(standby.popen, 1.0)  # died idle: reaped, replaced below
            path, log = self._log_file(old.name)
            proc = start_module(old.module, old.argv, stderr=log, env=self.env, cwd=str(REPO))
            new = Launched(old.name, proc, path, old.argv, module=old.module)
        self.services[self.services.index(old)] = new
        if standby is not None:
            self.keep_warm(old.name)
        return new, warm

    def forget(self, old: Launched) -> None:
        """Stop counting a dead service as part of the stack (it is reported elsewhere)."""
        self.services.remove(old)

    def stop(self, timeout_s: float = 5.0) -> list[str]:
        """SIGTERM every service, then every router; returns the names that had to be killed.

        The recorder gets ``RECORDER_STOP_S``: it runs niced and may be behind, and what
        it has received but not written would be lost to a SIGKILL.
        """
        killed = []
        for p in self.standbys.values():  # their pipe closed, they exit by themselves
            if stop_process(p.popen, timeout_s)[1]:
                killed.append(f"{p.name} (standby)")
        self.standbys.clear()
        for p in reversed(self.services):
            wait_s = max(timeout_s, RECORDER_STOP_S) if p.name == "recorder" else timeout_s
            if stop_process(p.popen, wait_s)[1]:
                killed.append(p.name)
        for p in reversed(self.routers):
            if stop_process(p.popen, timeout_s)[1]:
                killed.append(p.name)
        for handle in self._logs:
            with contextlib.suppress(OSError):
                handle.close()
        self._logs.clear()
        return killed


def client_node(
    endpoint: str, service: str, vehicle: str
) -> contextlib.AbstractContextManager[ZenohNode]:
    """An in-process Zenoh client node of the router at ``endpoint`` (scouting off)."""
    config = build_config(mode="client", connect=[endpoint], multicast_scouting=False, env={})
    return ZenohNode.open(service, vehicle, config)


def wait_alive(
    node: ZenohNode, services: Sequence[str], stack: Stack | None = None, timeout_s: float = 30.0
) -> None:
    """Wait until every service's liveliness token is seen.

    Raises
    ------
    RuntimeError
        Naming the services still missing after ``timeout_s``, or one that exited.
    """
    watches = {name: node.watch_alive(name) for name in services}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(w.alive for w in watches.values()):
            return
        if stack is not None and (dead := stack.exited()):
            names = ", ".join(
                f"{p.name} (exit {p.popen.returncode}, log {p.log_path})" for p in dead
            )
            raise RuntimeError(f"exited before the run started: {names}")
        node.sleep(0.05)
        if not node.ok():
            raise RuntimeError("interrupted while waiting for the services")
    missing = [n for n, w in watches.items() if not w.alive]
    raise RuntimeError(f"no liveliness token after {timeout_s} s from: {', '.join(missing)}")


@contextlib.contextmanager
def bridge_in_thread(
    endpoint: str, vehicle: str, backend: Any, settings: BridgeSettings, observer: str = "bench"
) -> Iterator[tuple[ZenohNode, Any, Callable[[], bool]]]:
    """The bridge with ``backend`` (a real one, or a fake's) in a thread of this process, on
    ``endpoint``: yields an observer node named ``observer``, the ``Bridge`` and a stop
    (idempotent; True once the thread has ended), called on the way out too."""
    import threading

    from services.bebop_bridge.service import Bridge

    with (
        client_node(endpoint, "bebop_bridge", vehicle) as bridge_node,
        client_node(endpoint, observer, vehicle) as node,
    ):
        bridge = Bridge(bridge_node, settings, backend)
        thread = threading.Thread(target=bridge.run, name="bridge", daemon=True)
        thread.start()

        def stop() -> bool:
            bridge_node.request_stop("run over")
            thread.join(10.0)
            return not thread.is_alive()

        try:
            yield node, bridge, stop
        finally:
            stop()


@contextlib.contextmanager
def one_machine(opts: RunOptions, log_dir: Path) -> Iterator[tuple[Stack, str]]:
    """Router + every service on loopback; yields the stack and the router endpoint."""
    with Stack(log_dir) as stack:
        endpoint = stack.start_router("router", port=opts.router_port)
        for spec in service_specs(opts):
            stack.start_service(spec, endpoint)
            if spec.name == "recorder":
                _wait_recorder(stack, endpoint, opts.vehicle)
        yield stack, endpoint


@contextlib.contextmanager
def split(
    opts: RunOptions,
    log_dir: Path,
    *,
    ground_port: int | None = None,
    link_connect: str | None = None,
) -> Iterator[tuple[Stack, str, str]]:
    """Air and ground routers joined over loopback, each side's services on its router.

    The ground router (``config/ground-router.json5``) listens on loopback in plain TCP
    (``ground_port``) for the ground services and on the link endpoint (``stack.link``)
    in mutual TLS; the air router (``config/air-router.json5``) connects to the link
    with its ``air`` certificate. Certificates come from ``opts.certs_dir`` or a
    throw-away CA made for the run (``stack.certs_dir``). With ``opts.insecure`` the link
    is plain TCP and the air router names the ground router by its Zenoh id.
    ``link_connect`` is where the air router connects instead of ``stack.link`` (a
    relay in front of it, in the tests). Yields the stack, the air and the ground
    (loopback) endpoints.
    """
    with contextlib.ExitStack() as scope:
        stack = scope.enter_context(Stack(log_dir))
        link_port = opts.link_port if opts.link_port is not None else free_tcp_port()
        if opts.insecure:
            stack.link = f"tcp/{LOOPBACK}:{link_port}"
            ground_extra, air_extra = ["--insecure-link", "ground"], ["--insecure-link", "air"]
        else:
            certs = (
                Path(opts.certs_dir)
                if opts.certs_dir
                else make_run_certs(
                    scope.enter_context(tempfile.TemporaryDirectory(prefix="helipad-certs-"))
                )
            )
            stack.link, stack.certs_dir = f"tls/{LOOPBACK}:{link_port}", certs
            ground_extra = ["--log-refusals", *_tls_argv(certs, "ground")]
            air_extra = ["--log-refusals", *_tls_argv(certs, "air")]
        ground = stack.start_router(
            "ground-router",
            port=ground_port,
            config=GROUND_ROUTER_CONFIG,
            extra=["--listen", stack.link, *ground_extra],
        )
        air = stack.start_router(
            "air-router",
            port=opts.router_port,
            config=AIR_ROUTER_CONFIG,
            connect=[link_connect or stack.link],
            extra=air_extra,
        )
        for spec in service_specs(opts):
            stack.start_service(spec, ground if is_ground(spec) else air)
            if spec.name == "recorder":
                _wait_recorder(stack, air, opts.vehicle)
        yield stack, air, ground


def _tls_argv(certs: Path, name: str) -> list[str]:
    """``--cert/--key/--ca`` for certificate ``name`` of a ``helipad certs`` directory."""
    own = cert_files(certs, name)
    for path in (own.cert, own.key, cert_files(certs, "ca").cert):
        if not path.is_file():
            raise ValueError(f"certificates: no {path} (helipad certs issue {certs} {name} ...)")
    return TlsFiles(str(own.cert), str(own.key), str(cert_files(certs, "ca").cert)).argv()


def _wait_recorder(stack: Stack, endpoint: str, vehicle: str) -> None:
    """Wait for the recorder's token (declared once it subscribes) before anything publishes.

    A sample put before a subscription has reached the router is not delivered to it:
    without this wait the bridge's first frames could be missing from the recording.
    The token is awaited through ``endpoint`` (the air router when split), so the
    subscription is known on the side where the publishers are.
    """
    with client_node(endpoint, "up-recorder-wait", vehicle) as node:
        wait_alive(node, ["recorder"], stack)


def restart_router(stack: Stack, name: str) -> str:
    """Start again a stopped router of ``stack`` on the same port with the same flags."""
    old = stack.find(name)
    if old.popen.poll() is None:
        raise RuntimeError(f"{name} is still running")
    assert old.port is not None
    path, log = stack._log_file(name)
    proc, endpoint = _start_router(old.port, extra_args=old.argv, stderr=log, env=stack.env)
    stack.routers.append(Launched(name, proc, path, old.argv, old.port))
    return endpoint


# -- supervision: restart what crashed, land on a crash loop ----------------------------


class CrashLoop:
    """Counts one service's exits; a loop is ``count`` exits within ``window_s`` seconds."""

    def __init__(self, count: int = CRASH_LOOP_COUNT, window_s: float = CRASH_LOOP_WINDOW_S):
        if count < 1 or not window_s > 0:
            raise ValueError(f"count >= 1 and window_s > 0, got {count}, {window_s}")
        self.count, self.window_s = count, window_s
        self._exits: dict[str, list[float]] = {}

    def exited(self, service: str, now_s: float) -> bool:
        """Record an exit at ``now_s``; True when it makes a crash loop."""
        recent = [t for t in self._exits.get(service, []) if now_s - t < self.window_s]
        recent.append(now_s)
        self._exits[service] = recent
        return len(recent) >= self.count


@dataclass
class Restart:
    """One restart: which service, how it had ended, when (seconds on ``fly``'s clock), and
    whether a warm standby took over (False: started cold, seconds slower)."""

    service: str
    exit_code: int
    exited_at_s: float
    restarted_at_s: float
    warm: bool = False


class Supervisor:
    """Restarts a crashed tracker, ibvs or detector at once; lands in place on a crash loop.

    ``tick`` is called by ``Observer.until_landed`` every 50 ms, so a crash is seen and
    the service started again within one tick. With ``warm`` (the default) each of those
    services has a standby kept by the stack (imported and idle, no session: see
    ``services.common.standby``), and a restart releases it: the service is back in a
    fraction of a second instead of a Python start-up's seconds; a new standby is then
    started for the next crash. Meanwhile the drone holds by itself: the bridge hovers
    when its velocity commands stop (its watchdog), and the ibvs holds without a track.
    A crash loop (``CRASH_LOOP_COUNT`` exits of one service in ``CRASH_LOOP_WINDOW_S``)
    sends ``cmd/land`` with the reason, and ``crash_loop`` says it; the stack then
    forgets the dead service so the touchdown is awaited.
    """

    def __init__(
        self,
        stack: Stack,
        restartable: Sequence[str] = RESTARTABLE,
        loop: CrashLoop | None = None,
        clock: Callable[[], float] = time.monotonic,
        *,
        warm: bool = True,
    ) -> None:
        self.stack = stack
        self.restartable = tuple(restartable)
        self.loop = loop or CrashLoop()
        self.clock = clock
        self.restarts: list[Restart] = []
        self.crash_loop: str | None = None
        if warm:
            running = {p.name for p in stack.services}
            for name in self.restartable:
                if name in running:
                    stack.keep_warm(name)

    def tick(self, observer: Observer) -> None:
        for dead in self.stack.exited():
            if dead.name not in self.restartable:
                continue  # the bridge, the recorder: until_landed reports them
            now = self.clock()
            code = dead.popen.returncode
            if self.crash_loop is not None or self.loop.exited(dead.name, now):
                self.stack.forget(dead)
                if self.crash_loop is None:
                    self.crash_loop = (
                        f"crash loop: {dead.name} exited {self.loop.count} times "
                        f"within {self.loop.window_s:g} s (last exit {code})"
                    )
                    observer.node.log.error("%s; landing in place", self.crash_loop)
                    observer.node.publisher("cmd/land", LandCommand).put(
                        LandCommand(time.time_ns(), self.crash_loop)
                    )
                continue
            _, warm = self.stack.restart(dead)
            observer.node.log.warning(
                "%s exited (%s) mid-flight: restarted (%s)",
                dead.name,
                code,
                "standby released" if warm else "cold start",
            )
            self.restarts.append(Restart(dead.name, code, now, self.clock(), warm))


# -- one landing, observed ------------------------------------------------------------


@dataclass
class Observation:
    """What ``fly`` saw on the bus."""

    airborne: bool = False
    landed: bool = False
    last_state: str = ""
    truth: SimTruth | None = None
    track_seqs: set[int] = field(default_factory=set)
    takeoff_at_s: float | None = None
    landed_at_s: float | None = None

    def on_state(self, state: VehicleState, now_s: float) -> None:
        self.last_state = state.flying_state
        if state.flying_state in ("takingoff", "hovering", "flying"):
            self.airborne = True
        elif state.flying_state == "landed" and self.airborne and not self.landed:
            self.landed, self.landed_at_s = True, now_s

    def dropped(self) -> int:
        """Frames the tracker skipped: gaps in the seqs of its tracks."""
        if not self.track_seqs:
            return 0
        return max(self.track_seqs) - min(self.track_seqs) + 1 - len(self.track_seqs)


def truth_errors(truth: SimTruth | None, asked_yaw_rad: float = 0.0) -> tuple[float | None, ...]:
    """``(pos_err_m, yaw_err_deg)`` of the drone over the pad; yaw modulo 180 (the H's symmetry)."""
    if truth is None:
        return None, None
    pos = math.hypot(truth.drone_x_m - truth.pad_x_m, truth.drone_y_m - truth.pad_y_m)
    d = truth.drone_yaw_rad - truth.pad_yaw_rad - asked_yaw_rad
    d = (d + math.pi / 2) % math.pi - math.pi / 2
    return round(pos, 4), round(abs(math.degrees(d)), 3)


class Observer:
    """Watches a flight from an in-process node: state, truth, tracks; takes off, waits.

    Used by ``fly`` and by the integration tests (which add their own faults meanwhile).
    """

    def __init__(self, node: ZenohNode) -> None:
        self.node = node
        self.obs = Observation()
        self._states = node.subscribe("state", VehicleState, depth=64)
        self._truths = node.subscribe("sim/truth", SimTruth)
        self._tracks = node.subscribe("track", Track, depth=256)
        self._status = node.subscribe("bridge/status", BridgeStatus)
        self.last_track: Track | None = None
        #: The newest ``bridge/status``: the source of the run's summary figures.
        self.last_status: BridgeStatus | None = None

    def poll(self) -> Observation:
        """Take in everything received so far."""
        now = self.node.now_s()
        for state in self._states.drain():
            self.obs.on_state(state, now)
        truth = self._truths.try_recv()
        if truth is not None:
            self.obs.truth = truth
        for track in self._tracks.drain():
            self.obs.track_seqs.add(track.seq)
            self.last_track = track
        status = self._status.try_recv()
        if status is not None:
            self.last_status = status
        return self.obs

    def wait_status(
        self, predicate: Callable[[BridgeStatus], bool], timeout_s: float
    ) -> BridgeStatus | None:
        """The first ``bridge/status`` (the last one held included) that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll()
            if self.last_status is not None and predicate(self.last_status):
                return self.last_status
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.02)  # the node may be stopping: its waits would return at once

    def take_off(self, stack: Stack, timeout_s: float = 20.0) -> None:
        """Send ``cmd/takeoff`` until the bridge reports leaving the ground.

        Raises
        ------
        RuntimeError
            If a service exits or the vehicle does not leave the ground in time.
        """
        takeoff = self.node.publisher("cmd/takeoff", TakeoffCommand)
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while self.node.ok() and time.monotonic() < deadline:
            if self.poll().airborne:
                self.obs.takeoff_at_s = self.node.now_s()
                return
            if self.obs.last_state and time.monotonic() >= next_send:
                # The bridge's first state may precede its subscribers being matched: repeat.
                takeoff.put(TakeoffCommand(time.time_ns(), "helipad up"))
                next_send = time.monotonic() + 0.5
            if stack.exited():
                raise RuntimeError(f"a service exited before take-off; logs in {stack.log_dir}")
            self.node.wait(0.05)
        if self.node.ok():
            raise RuntimeError(
                f"the vehicle did not take off within {timeout_s} s (last state "
                f"{self.obs.last_state or 'none'}); logs in {stack.log_dir}"
            )

    def until_landed(
        self,
        stack: Stack,
        timeout_s: float,
        on_tick: Callable[[Observer], None] | None = None,
    ) -> bool:
        """Wait for the touchdown; False on timeout, interruption or a service exiting."""
        deadline = time.monotonic() + timeout_s
        while self.node.ok() and time.monotonic() < deadline:
            self.node.wait(0.05)
            if self.poll().landed:
                return True
            if on_tick is not None:
                on_tick(self)
            if dead := stack.exited():
                self.node.log.error(
                    "a service exited mid-flight: %s",
                    ", ".join(f"{p.name} ({p.popen.returncode})" for p in dead),
                )
                return False
        return False

    def bring_down(self, backend: str, wait_s: float) -> None:
        """Interrupted or timed out: land the simulated drone, hover a real one."""
        if not self.obs.airborne or self.obs.landed:
            return
        if backend != "sim":
            self.node.log.warning("hovering the drone before stopping: land it by hand")
            self.node.publisher("cmd/hover", HoverCommand).put(
                HoverCommand(time.time_ns(), "helipad up stop")
            )
            return
        self.node.log.warning("landing the drone before stopping")
        self.node.publisher("cmd/land", LandCommand).put(
            LandCommand(time.time_ns(), "helipad up stop")
        )
        deadline = time.monotonic() + wait_s
        with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C: stop waiting
            while time.monotonic() < deadline and not self.obs.landed:
                time.sleep(0.05)  # the node may be stopping: its waits would return at once
                self.poll()


def fly(
    opts: RunOptions,
    log_dir: Path,
    *,
    timeout_s: float,
    split_run: bool = False,
    land_wait_s: float = 8.0,
) -> dict[str, Any]:
    """Start everything, take off, let the landing logic land, stop everything; the summary.

    SIGINT/SIGTERM while flying: land (sim) or hover (bebop), wait up to ``land_wait_s``
    for the touchdown, then stop. A touchdown forced that way (or after the timeout) is
    not a landing: ``landed`` is false. Raises RuntimeError when the system does not start.
    """
    names = [
        *SERVICES,
        *(["recorder"] if opts.record else []),
        *(["viz"] if opts.viz_port is not None else []),
    ]
    interrupted = landed = False
    with stop_on_signals() as signals:
        ctx = split(opts, log_dir) if split_run else one_machine(opts, log_dir)
        with ctx as started:
            stack, endpoint = started[0], started[1]
            with client_node(endpoint, "up", opts.vehicle) as node:
                signals.attach(node)
                observer = Observer(node)
                supervisor = Supervisor(stack)  # its standbys warm up meanwhile
                wait_alive(node, names, stack)
                observer.take_off(stack)
                landed = observer.until_landed(stack, timeout_s, on_tick=supervisor.tick)
                interrupted = not node.ok()
                if not landed:
                    observer.bring_down(opts.backend, land_wait_s)
                # The bridge publishes bridge/status on the touchdown: the final figures.
                status = observer.wait_status(lambda s: s.flying_state == "landed", 1.5)
                status = status or observer.last_status
                obs = observer.obs
    stats = _read_stats(opts.stats_file)
    if status is not None and status.safety_state == "emergency":
        landed = False  # put down by an emergency stop: not a landing
    if supervisor.crash_loop is not None:
        landed = False  # put down in place: not a landing on the pad
    pos_err, yaw_err = truth_errors(obs.truth)
    flight_s = None
    if obs.takeoff_at_s is not None and obs.landed_at_s is not None:
        flight_s = round(obs.landed_at_s - obs.takeoff_at_s, 2)
    lat = stats.get("latency_ms", {})
    latency = {k: lat.get(k) for k in ("p50", "p95", "p99")}
    frames = stats.get("frames_published")
    if status is not None:  # the source; the stats file is the fallback
        frames = status.frames_published
        counted = status.latency_count > 0
        latency = {
            "p50": status.latency_p50_ms if counted else None,
            "p95": status.latency_p95_ms if counted else None,
            "p99": status.latency_p99_ms if counted else None,
        }
    return {
        "landed": bool(landed and not interrupted),
        "pos_err_m": pos_err,
        "yaw_err_deg": yaw_err,
        "time_s": flight_s,
        "frames": frames,
        "latency_ms": latency,
        "dropped": obs.dropped(),
        "record": opts.record,
        "interrupted": interrupted,
        "bridge": stats,
        "bridge_status": None if status is None else to_json_dict(status),
        "restarts": [
            {
                "service": r.service,
                "exit": r.exit_code,
                "restart_s": round(r.restarted_at_s - r.exited_at_s, 3),
                "warm": r.warm,
            }
            for r in supervisor.restarts
        ],
        "crash_loop": supervisor.crash_loop,
    }


def _read_stats(path: str | None) -> dict[str, Any]:
    if not path:
        return {}
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


__all__ = [
    "LOOPBACK",
    "RunOptions",
    "ServiceSpec",
    "Stack",
    "client_node",
    "fly",
    "one_machine",
    "service_specs",
    "split",
    "wait_alive",
]
