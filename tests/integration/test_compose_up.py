"""``docker compose up``, for real: the image built, the stack up, a landing, ``down``, the file.

The Docker engine and Compose v2 come from ``docker/dev-engine.sh`` (the project's own
script: Debian packages, dockerd, and a local base image where Docker Hub is out of
reach). The tests skip only where no engine can run: none answers and this is not root
(or has no apt-get) to install and start one.

What runs is docker-compose.yml as it is, with one override written per test:

* network: production uses the host network (the bridge must reach the Bebop's Wi-Fi).
  Here each side gets its own network namespace instead, its router's (``network_mode:
  service:<router>``), so the services still reach their router at tcp/127.0.0.1:7447
  as in production, nothing binds a port of the CI machine, and the split's two sides
  are really apart: the air and ground routers share only a Docker network (``link``,
  internal) over which the air router reaches the ground router's port 7448 in mutual
  TLS, as it would over Wi-Fi (``HELIPAD_GROUND_LINK=tls/ground-router:7448``).
* the recorder's /data is a folder of the test; the split's certificates are made for the
  test by ``helipad certs`` (the ground's naming ``ground-router``, the host the air router
  dials), one folder per side holding only that side's key.

Commands, image, config files and router rules are the production ones. Everything a
test looks at is seen from inside a router's namespace: ``helipad cmd takeoff --connect
tcp/127.0.0.1:7447`` through ``docker compose exec``, and ``compose_probe.py`` (piped into
``python -``) for the landing's summary and, on the ground, what crossed the link. Each run
is its own compose project (unique name); containers, networks and volumes are removed
whatever happens.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from schemas.keys import KEYS
from services.mcaptools.inspect import inspect_file

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
DEV_ENGINE = REPO / "docker" / "dev-engine.sh"
PROBE = Path(__file__).with_name("compose_probe.py")
ONBOARD_ONLY = sorted(k.name for k in KEYS if not k.crosses_link)
LOCAL_SERVICES = ["bebop_bridge", "tracker", "ibvs", "detector", "recorder", "viz"]
AIR_SERVICES = ["bebop_bridge", "tracker", "ibvs"]
GROUND_SERVICES = ["detector", "recorder", "viz"]
#: Seconds from take-off to touchdown at most (a landing here takes 10-40 s).
LANDING_TIMEOUT_S = 120.0


def _engine_ready() -> bool:
    if shutil.which("docker") is None:
        return False
    check = subprocess.run(["bash", str(DEV_ENGINE), "check"], capture_output=True, timeout=60)
    return check.returncode == 0


@pytest.fixture(scope="module")
def base_image() -> str:
    """An engine with compose v2 running, and the base image to build on (its name)."""
    if not _engine_ready():
        if os.geteuid() != 0:
            pytest.skip(
                "no Docker engine with compose v2 answers, and not root to install "
                "and start one (sudo docker/dev-engine.sh)"
            )
        if shutil.which("apt-get") is None:
            pytest.skip("no Docker engine with compose v2, and no apt-get to install one")
    # Idempotent: about a second when everything is there (first run: see README).
    proc = subprocess.run(["bash", str(DEV_ENGINE)], capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        pytest.fail(f"docker/dev-engine.sh failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc.stdout.strip().splitlines()[-1]


class Compose:
    """One compose project of docker-compose.yml plus a test override."""

    def __init__(
        self,
        tmp: Path,
        profiles: list[str],
        override: str,
        base_image: str,
        env: dict[str, str] | None = None,
    ) -> None:
        self.project = f"helipad-test-{uuid.uuid4().hex[:10]}"
        path = tmp / "compose.override.yml"
        path.write_text(override)
        self.argv = [
            "docker",
            "compose",
            "--project-name",
            self.project,
            "--project-directory",
            str(REPO),
            "-f",
            str(REPO / "docker-compose.yml"),
            "-f",
            str(path),
        ]
        # COMPOSE_PROFILES here wins over the .env file's default (local).
        self.env = {
            **os.environ,
            "COMPOSE_PROFILES": ",".join(profiles),
            "HELIPAD_BASE_IMAGE": base_image,
            **(env or {}),
        }
        self.probes: list[subprocess.Popen[str]] = []

    def run(self, *args: str, timeout: float, check: bool = True) -> str:
        proc = subprocess.run(
            [*self.argv, *args], env=self.env, capture_output=True, text=True, timeout=timeout
        )
        if check and proc.returncode != 0:
            raise AssertionError(
                f"docker compose {' '.join(args)}: exit {proc.returncode}\n"
                f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}\n{self.logs()}"
            )
        return proc.stdout

    def logs(self) -> str:
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            proc = subprocess.run(
                [*self.argv, "logs", "--no-color", "--tail", "15"],
                env=self.env,
                capture_output=True,
                text=True,
                timeout=60,
            )
            return proc.stdout[-6000:]
        return "(no logs)"

    def probe(self, router: str, mode: str, services: list[str]) -> subprocess.Popen[str]:
        """``compose_probe.py MODE`` inside ``router``'s namespace; returns once it is READY."""
        with open(PROBE) as script:
            proc = subprocess.Popen(
                [
                    *self.argv,
                    "exec",
                    "-T",
                    router,
                    "python",
                    "-",
                    mode,
                    str(LANDING_TIMEOUT_S),
                    *services,
                ],
                env=self.env,
                stdin=script,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        self.probes.append(proc)
        line = _read_line(proc, 90.0)
        assert line == "READY", f"{mode} probe on {router}: {line!r}\n{self.logs()}"
        return proc

    def helipad_cmd(
        self, router: str, action: str, *zenoh: str, timeout_s: float = 20.0, check: bool = True
    ) -> dict[str, object]:
        """``helipad cmd ACTION`` in ``router``'s namespace (default: its loopback port)."""
        zenoh = zenoh or ("--connect", "tcp/127.0.0.1:7447")
        out = self.run(
            "exec",
            "-T",
            router,
            "helipad",
            "cmd",
            action,
            *zenoh,
            "--timeout",
            str(timeout_s),
            timeout=60 + timeout_s,
            check=check,
        )
        lines = out.strip().splitlines()
        return json.loads(lines[-1]) if lines else {"ok": None, "stdout": out}

    def containers(self) -> dict[str, tuple[int, int]]:
        """Service name -> (restart count, exit code) of every container of the project."""
        ids = self.run("ps", "-a", "-q", timeout=30).split()
        out = subprocess.run(
            [
                "docker",
                "inspect",
                "--format",
                '{{index .Config.Labels "com.docker.compose.service"}} {{.RestartCount}} '
                "{{.State.ExitCode}}",
                *ids,
            ],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        ).stdout
        rows = (line.split() for line in out.splitlines() if line.strip())
        return {name: (int(restarts), int(code)) for name, restarts, code in rows}

    def close(self) -> None:
        for proc in self.probes:
            if proc.poll() is None:
                proc.kill()
            with contextlib.suppress(subprocess.SubprocessError):
                proc.communicate(timeout=10)
        subprocess.run(
            [*self.argv, "down", "--volumes", "--remove-orphans", "--timeout", "10"],
            env=self.env,
            capture_output=True,
            timeout=120,
        )


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The next stdout line of ``proc`` within ``timeout_s``; its stderr tail if it ends."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while (left := deadline - time.monotonic()) > 0:
            if sel.select(timeout=left):
                line = proc.stdout.readline()
                if line:
                    return line.strip()
                err = proc.stderr.read() if proc.stderr else ""
                return f"(ended, exit {proc.wait()}) {err[-2000:]}"
    return f"(nothing within {timeout_s} s)"


@contextlib.contextmanager
def compose(*args: object, **kwargs: object) -> Iterator[Compose]:
    stack = Compose(*args, **kwargs)  # type: ignore[arg-type]
    try:
        yield stack
    finally:
        stack.close()


def _in_namespace_of(router: str, services: list[str], data: Path) -> str:
    """Override lines: ``services`` in ``router``'s network namespace, /data in ``data``."""
    text = ""
    for name in services:
        text += f'  {name}:\n    network_mode: "service:{router}"\n'
        if name == "recorder":
            text += f"    volumes:\n      - {data}:/data\n"
    return text


def _data_dir(tmp_path: Path) -> Path:
    data = tmp_path / "data"
    data.mkdir()
    data.chmod(0o777)  # the recorder runs as the image's user (uid 1000)
    return data


def _stop_and_check(stack: Compose) -> dict[str, tuple[int, int]]:
    """``docker compose stop`` (SIGTERM, as ``down`` does): every process ends cleanly."""
    stack.run("stop", "--timeout", "15", timeout=120)
    states = stack.containers()
    bad = {name: rc for name, rc in states.items() if rc != (0, 0)}
    assert not bad, f"(restarts, exit code) not (0, 0): {bad}\n{stack.logs()}"
    return states


def _read_back(path: Path) -> dict[str, int]:
    ins = inspect_file(path)
    assert ins.complete and ins.problem is None, ins.problem
    assert ins.decode_errors == 0 and ins.chunks_bad == 0
    return {c.topic.split("/", 2)[2]: c.count for c in ins.channels if c.kind == "raw"}


def _helipad(*args: str) -> None:
    """The project's own ``helipad`` command (this checkout's), failing the test on an error."""
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert proc.returncode == 0, f"helipad {' '.join(args)}: {proc.stderr[-2000:]}"


#: Where the certificates are in the routers' containers (docker-compose.yml).
CERTS_IN = "/etc/helipad/certs"


def _split_certs(tmp_path: Path) -> tuple[Path, Path]:
    """A CA and the split's certificates by ``helipad certs``; (air folder, ground folder).

    Each side's folder holds ``ca.pem`` and its own certificates only, as the README says
    to place them: the drone ``air``, the ground station ``ground`` (naming
    ``ground-router``, the host the air router dials) and an ``operator`` console.
    """
    ca = tmp_path / "ca"
    _helipad("certs", "init", str(ca))
    _helipad("certs", "issue", str(ca), "air", "--role", "air")
    _helipad("certs", "issue", str(ca), "ground", "--role", "ground", "--host", "ground-router")
    _helipad("certs", "issue", str(ca), "operator", "--role", "operator")
    sides = {"air": ("air",), "ground": ("ground", "operator")}
    out = []
    for side, names in sides.items():
        d = tmp_path / f"certs-{side}"
        d.mkdir(mode=0o700)
        for name in ("ca.pem", *(f"{n}.{ext}" for n in names for ext in ("pem", "key"))):
            shutil.copy2(ca / name, d / name)  # keys stay 0600
        if os.geteuid() == 0:  # the routers run as the image's user
            for path in (d, *d.iterdir()):
                os.chown(path, 1000, 1000)
        out.append(d)
    return out[0], out[1]


def _landing_figures(summary: dict) -> dict[str, object]:
    status = summary["bridge_status"] or {}
    return {
        "pos_err_m": summary["pos_err_m"],
        "yaw_err_deg": summary["yaw_err_deg"],
        "flight_s": summary["time_s"],
        "frames": status.get("frames_published"),
        "latency_p50_ms": status.get("latency_p50_ms"),
        "latency_p95_ms": status.get("latency_p95_ms"),
    }


@pytest.mark.timeout(1800)  # the first run on a machine builds the base image and the image
def test_compose_up_local_lands_and_down_leaves_a_whole_recording(tmp_path, base_image):
    data = _data_dir(tmp_path)
    override = "services:\n  router:\n    network_mode: !reset null\n" + _in_namespace_of(
        "router", LOCAL_SERVICES, data
    )
    t0 = time.monotonic()
    with compose(tmp_path, ["local"], override, base_image) as stack:
        stack.run("up", "--detach", timeout=1500)  # builds the image (cached: seconds)
        up_s = time.monotonic() - t0
        observer = stack.probe("router", "observe", LOCAL_SERVICES)
        ack = stack.helipad_cmd("router", "takeoff")
        assert ack["ok"] is True and ack["accepted"] is True, ack
        line = _read_line(observer, LANDING_TIMEOUT_S + 30)
        summary = json.loads(line) if line.startswith("{") else pytest.fail(line)
        assert summary["landed"] is True, f"{summary}\n{stack.logs()}"
        assert summary["bridge_status"]["flying_state"] == "landed"
        _stop_and_check(stack)
        stack.run("down", "--volumes", "--timeout", "15", timeout=120)
    counts = _read_back(data / "run.mcap")
    figures = _landing_figures(summary)
    print(
        f"\ncompose local: up {up_s:.1f} s, total {time.monotonic() - t0:.1f} s; "
        f"landing {figures}; recorded {sum(counts.values())} messages"
    )
    assert summary["pos_err_m"] < 0.10 and summary["yaw_err_deg"] < 5.0, figures
    assert figures["latency_p50_ms"] and figures["latency_p50_ms"] > 0
    assert counts.get("cmd/takeoff", 0) >= 1 and counts.get("cmd/land", 0) >= 1, counts
    assert counts.get("camera/image", 0) > 100 and counts.get("detection", 0) > 0, counts
    assert counts.get("bridge/status", 0) > 0 and counts.get("sim/truth", 0) > 0, counts


@pytest.mark.timeout(900)
def test_compose_split_air_and_ground_apart_land_with_the_ground_detector(tmp_path, base_image):
    data = _data_dir(tmp_path)
    air_certs, ground_certs = _split_certs(tmp_path)
    # Not root: the routers run as this user, who owns the keys (root gives them to uid 1000).
    user = "" if os.geteuid() == 0 else f'    user: "{os.getuid()}:{os.getgid()}"\n'
    override = (
        "services:\n"
        "  air-router:\n    network_mode: !reset null\n    networks: [link]\n"
        + user
        + f"    volumes:\n      - {air_certs}:{CERTS_IN}:ro\n"
        "  ground-router:\n    network_mode: !reset null\n    networks: [link]\n"
        + user
        + _in_namespace_of("air-router", AIR_SERVICES, data)
        + _in_namespace_of("ground-router", GROUND_SERVICES, data)
        + "networks:\n  link:\n    internal: true\n"
    )
    t0 = time.monotonic()
    env = {"HELIPAD_GROUND_LINK": "tls/ground-router:7448", "HELIPAD_CERTS": str(ground_certs)}
    operator = (
        "--connect",
        "tls/127.0.0.1:7448",
        "--cert",
        f"{CERTS_IN}/operator.pem",
        "--key",
        f"{CERTS_IN}/operator.key",
        "--ca",
        f"{CERTS_IN}/ca.pem",
    )
    with compose(tmp_path, ["air", "ground"], override, base_image, env=env) as stack:
        stack.run("up", "--detach", timeout=900)
        up_s = time.monotonic() - t0
        observer = stack.probe("air-router", "observe", AIR_SERVICES)
        # The ground sees the drone's tokens: the TLS link is up before the take-off.
        spy = stack.probe("ground-router", "spy", [*GROUND_SERVICES, "bebop_bridge"])
        # Take-off is never taken from the ground: a ground client's cmd/takeoff is dropped
        # (by its role), so the bridge never acknowledges it.
        refused = stack.helipad_cmd("ground-router", "takeoff", timeout_s=3.0, check=False)
        assert refused["ok"] is False and not refused.get("acknowledged"), refused
        # An operator console on the ground station: TLS to the link port, its own role.
        status = stack.helipad_cmd("ground-router", "status", *operator)
        assert status.get("flying_state") and status.get("safety_state"), status
        ack = stack.helipad_cmd("air-router", "takeoff")  # on board: the drone's own zone
        assert ack["ok"] is True and ack["accepted"] is True, ack
        line = _read_line(observer, LANDING_TIMEOUT_S + 30)
        summary = json.loads(line) if line.startswith("{") else pytest.fail(line)
        line = _read_line(spy, 30)
        ground = json.loads(line) if line.startswith("{") else pytest.fail(line)
        assert summary["landed"] is True, f"{summary}\n{stack.logs()}"
        _stop_and_check(stack)
        stack.run("down", "--volumes", "--timeout", "15", timeout=120)
    counts = _read_back(data / "run.mcap")
    figures = _landing_figures(summary)
    received = ground["received"]
    print(
        f"\ncompose split (mutual TLS): up {up_s:.1f} s, total {time.monotonic() - t0:.1f} s; "
        f"landing {figures}; on the ground {received}"
    )
    assert ground["landed"] is True, ground
    assert summary["pos_err_m"] < 0.10 and summary["yaw_err_deg"] < 5.0, figures
    # The detector is only on the ground: what tracked the pad came over the link.
    assert received["camera/search"] > 0 and received["detection"] > 0, received
    assert summary["tracks"] > 0
    assert received["bridge/status"] > 0 and received["state"] > 0, received
    # The routers' rules: nothing on-board-only reached the ground, nor its recording.
    assert {k: received[k] for k in ONBOARD_ONLY} == dict.fromkeys(ONBOARD_ONLY, 0), received
    assert not set(counts) & set(ONBOARD_ONLY), counts
    assert counts.get("detection", 0) > 0 and counts.get("cmd/land", 0) >= 1, counts
