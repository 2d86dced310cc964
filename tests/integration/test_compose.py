"""docker-compose.yml, checked without a Docker engine.

The file parses; every profile has one router and the services of its side
(docs/architecture.md §1.3); every config file it mounts exists and resolves for every
service; the split's routers hold the link in mutual TLS with the certificates they mount;
and every command it names starts here with the same arguments (ports swapped for free ones,
/config, /data and the certificates mapped to folders here) and declares its liveliness
token, then ends cleanly on SIGTERM. tests/integration/test_compose_up.py runs the file
itself with a Docker engine.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from services.common.certs import make_run_certs
from services.common.procs import free_tcp_port, stop_process, wait_for_tcp
from services.launch import (
    AIR_ROUTER_CONFIG,
    AIR_SERVICES,
    GROUND_ROUTER_CONFIG,
    GROUND_SERVICES,
    client_node,
    wait_alive,
)

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
ROUTERS = {"local": "router", "air": "air-router", "ground": "ground-router"}
OUR_SERVICES = {"bebop_bridge", "tracker", "ibvs", "detector", "recorder", "viz"}
#: Where the split's routers find their certificates (the configs name the same place).
CERTS_IN = "/etc/helipad/certs"


def _profile(profile: str) -> set[str]:
    return {name for name, svc in SERVICES.items() if profile in svc.get("profiles", [])}


def _dotenv() -> dict[str, str]:
    env = {}
    for line in (REPO / ".env").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition("=")
            env[key.strip()] = value.strip()
    return env


def _volume(short: str, env: dict[str, str]) -> tuple[str, str, str]:
    """A short-syntax volume, interpolated: (host path, container path, mode)."""
    host, target, *mode = _interpolate(short, env).split(":")
    return host, target, mode[0] if mode else "rw"


def _interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's ``${VAR:-default}`` interpolation."""

    def sub(m: re.Match[str]) -> str:
        return env.get(m.group(1)) or (m.group(3) or "")

    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", sub, value)


def test_compose_parses_with_a_router_and_restart_policy_everywhere():
    assert set(SERVICES) == set(ROUTERS.values()) | OUR_SERVICES
    for name, svc in SERVICES.items():
        assert svc["restart"] == "on-failure", name
        assert svc["network_mode"] == "host", name
        assert svc.get("profiles"), f"{name} has no profile: it would start in every deployment"
        # One image for everything, routers included (the same zenoh as the services).
        assert svc["image"] == "helipad-landing:latest", name
        assert svc["command"][:3] == ["python", "-m", f"services.{name.split('-')[-1]}"], name
    for name in OUR_SERVICES:
        assert "build" not in SERVICES[name], f"{name}: compose would build the image again"
        assert SERVICES[name]["pull_policy"] == "never", name
        assert SERVICES[name]["environment"]["HELIPAD_SETTINGS"] == "/config/helipad.yaml"
        # waits for whichever router its profile has
        for router in ROUTERS.values():
            assert SERVICES[name]["depends_on"][router] == {
                "condition": "service_healthy",
                "required": False,
            }
    for name in ROUTERS.values():
        # exactly one router per profile builds it, with the base as a build argument
        assert SERVICES[name]["build"]["dockerfile"] == "docker/Dockerfile", name
        assert "BASE_IMAGE" in SERVICES[name]["build"]["args"], name
        assert "healthcheck" in SERVICES[name], name


def test_default_profile_is_the_whole_system_on_one_machine():
    assert _dotenv()["COMPOSE_PROFILES"] == "local"
    assert _profile("local") == {"router"} | OUR_SERVICES


def test_split_profiles_match_the_tested_split_configuration():
    # The same sides as services.launch.split (tests/integration/test_split_landing.py).
    assert _profile("air") == {"air-router", *AIR_SERVICES}
    assert _profile("ground") == {"ground-router", *GROUND_SERVICES, "recorder", "viz"}
    air_cmd = SERVICES["air-router"]["command"]
    ground_cmd = SERVICES["ground-router"]["command"]
    assert air_cmd[air_cmd.index("--config") + 1] == f"/config/{AIR_ROUTER_CONFIG.name}"
    assert ground_cmd[ground_cmd.index("--config") + 1] == f"/config/{GROUND_ROUTER_CONFIG.name}"
    # the air router reaches the ground router's link port, which the ground config listens on,
    # in TLS (the default and .env alike); the services stay on loopback in plain TCP
    for env in (_dotenv(), {}):
        link = _interpolate(air_cmd[air_cmd.index("--connect") + 1], env)
        assert link.startswith("tls/") and link.endswith(":7448"), link
    assert "tls/0.0.0.0:7448" in ground_cmd
    assert "tls/0.0.0.0:7448" in GROUND_ROUTER_CONFIG.read_text()
    for name in OUR_SERVICES:
        assert "--cert" not in SERVICES[name]["command"], name
        assert "tcp/127.0.0.1:7447" in SERVICES[name]["command"], name


@pytest.mark.parametrize(("router", "role"), [("air-router", "air"), ("ground-router", "ground")])
def test_split_routers_mount_the_certificates_and_show_their_role(router, role):
    svc, cmd = SERVICES[router], SERVICES[router]["command"]
    for env in ({}, _dotenv(), {"HELIPAD_CERTS": "/srv/certs"}):
        mounts = {
            target: (host, mode)
            for host, target, mode in map(lambda v: _volume(v, env), svc["volumes"])
        }
        assert mounts[CERTS_IN] == (env.get("HELIPAD_CERTS", "./certs"), "ro"), mounts
        assert "/config" in mounts
    flags = {f: cmd[cmd.index(f) + 1] for f in ("--cert", "--key", "--ca")}
    assert flags == {
        "--cert": f"{CERTS_IN}/{role}.pem",
        "--key": f"{CERTS_IN}/{role}.key",
        "--ca": f"{CERTS_IN}/ca.pem",
    }
    # the same files as the router config names (what `helipad router --config` alone uses)
    config = (AIR_ROUTER_CONFIG if role == "air" else GROUND_ROUTER_CONFIG).read_text()
    assert all(path in config for path in flags.values()), flags
    # not every access-control decision traced in production (several lines per frame)
    assert "--log-refusals" not in cmd


@pytest.mark.parametrize(("router", "role"), [("air-router", "air"), ("ground-router", "ground")])
def test_split_router_without_its_certificate_says_which_file_is_missing(router, role, tmp_path):
    empty = tmp_path / "certs"
    empty.mkdir()
    argv = _local_argv(SERVICES[router]["command"], {}, REPO / "config", tmp_path, _dotenv(), empty)
    proc = subprocess.run([sys.executable, *argv[1:]], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"--cert: no file '{empty}/{role}.pem'" in lines[0], lines


def test_local_router_needs_no_certificates():
    router = SERVICES["router"]
    assert not any(CERTS_IN in v for v in router["volumes"])
    assert not any(str(w).startswith("tls/") or w == "--cert" for w in router["command"])


def test_every_mounted_file_exists_and_settings_resolve_for_every_service():
    from services.bebop_bridge.service import BridgeSettings
    from services.common.settings import resolve_settings
    from services.detector.service import DetectorSettings
    from services.ibvs.service import IbvsSettings
    from services.recorder.__main__ import RecorderSettings
    from services.tracker.service import TrackerSettings
    from services.viz.service import VizSettings

    for name, svc in SERVICES.items():
        for volume in svc.get("volumes", []):
            host = _volume(volume, {})[0]
            # ./data is made by the recorder; ./certs by the user (helipad certs, README)
            assert (REPO / host).exists() or host in ("./data", "./certs"), f"{name}: {host}"
        for word in svc.get("command", []):
            if str(word).startswith("/config/"):
                assert (REPO / "config" / word.removeprefix("/config/")).is_file(), word
    settings_file = REPO / "config" / "helipad.yaml"
    classes = {
        "bebop_bridge": BridgeSettings,
        "tracker": TrackerSettings,
        "detector": DetectorSettings,
        "ibvs": IbvsSettings,
        "recorder": RecorderSettings,
        "viz": VizSettings,
    }
    for service, cls in classes.items():
        resolve_settings(cls, service=service, file=settings_file, env={})


def test_dockerfile_copies_what_exists_and_installs_from_constraints():
    text = (REPO / "docker" / "Dockerfile").read_text()
    for line in text.splitlines():
        if line.startswith("COPY"):
            for src in line.split()[1:-1]:
                assert (REPO / src).exists(), src
    assert "-c constraints.txt" in text


def _local_argv(
    command: list[str],
    ports: dict[str, str],
    config_dir: Path,
    data: Path,
    env: dict[str, str] | None = None,
    certs: Path | None = None,
) -> list[str]:
    out = []
    for word in command:
        word = _interpolate(str(word), env or {})
        word = ports.get(word, word)  # a bare port number (--port 8765)
        for old, new in ports.items():
            word = word.replace(f":{old}", f":{new}")
        word = word.replace("/config/", f"{config_dir}/").replace("/data/", f"{data}/")
        if certs is not None:
            word = word.replace(f"{CERTS_IN}/", f"{certs}/")
        out.append(word)
    return out


def _engine_runs_compose() -> bool:
    """Whether test_compose_up.py can run (an engine and compose v2 answer)."""
    try:
        check = subprocess.run(
            ["bash", str(REPO / "docker" / "dev-engine.sh"), "check"],
            capture_output=True,
            timeout=60,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return check.returncode == 0


@pytest.mark.skipif(
    _engine_runs_compose(),
    reason="a Docker engine runs here: test_compose_up.py runs these commands "
    "in their containers (liveliness, exit 0 on SIGTERM, no restart)",
)
@pytest.mark.parametrize("profile", ["local", "air", "ground"])
def test_every_command_of_a_profile_starts_here_and_declares_liveliness(profile, tmp_path):
    ports = {
        "7447": str(free_tcp_port()),
        "7448": str(free_tcp_port()),
        "8765": str(free_tcp_port()),
    }
    env_file = _dotenv() | {"HELIPAD_GROUND_LINK": "tls/127.0.0.1:7448"}
    certs = make_run_certs(tmp_path / "certs")  # what the split's routers mount
    names = sorted(_profile(profile) - {ROUTERS[profile]})
    procs: list[subprocess.Popen[bytes]] = []
    logs = tmp_path / "logs"
    logs.mkdir()
    with contextlib.ExitStack() as files:
        try:
            router_cmd = SERVICES[ROUTERS[profile]]["command"]
            argv = _local_argv(router_cmd, ports, REPO / "config", tmp_path, env_file, certs)
            assert argv[:3] == ["python", "-m", "services.router"], argv
            router_log = files.enter_context(open(logs / "router.log", "wb"))
            router = subprocess.Popen([sys.executable, *argv[1:]], stderr=router_log)
            procs.append(router)
            wait_for_tcp(int(ports["7447"]), router, 10.0)
            for name in names:
                svc = SERVICES[name]
                env = dict(os.environ)
                for key, value in svc["environment"].items():
                    value = _interpolate(str(value), env_file)
                    env[key] = value.replace("/config/", f"{REPO}/config/")
                argv = _local_argv(svc["command"], ports, REPO / "config", tmp_path)
                assert argv[:2] == ["python", "-m"], name
                log = files.enter_context(open(logs / f"{name}.log", "wb"))
                procs.append(
                    subprocess.Popen(
                        [sys.executable, *argv[1:]],
                        env=env,
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.DEVNULL,
                        stderr=log,
                    )
                )
            endpoint = f"tcp/127.0.0.1:{ports['7447']}"
            with client_node(endpoint, "compose-test", "bebop1") as node:
                try:
                    wait_alive(node, names, timeout_s=45.0)
                except RuntimeError as exc:
                    tails = {p.name: p.read_text()[-800:] for p in logs.iterdir()}
                    pytest.fail(f"{exc}\n{tails}")
            for proc in procs[1:]:
                proc.send_signal(signal.SIGTERM)
            for name, proc in zip(names, procs[1:], strict=True):
                # One SIGTERM only: a second one is the runner's "stop now" (KeyboardInterrupt).
                try:
                    code = proc.wait(timeout=10.0)
                except subprocess.TimeoutExpired:
                    pytest.fail(f"{name} did not end within 10 s of SIGTERM")
                assert code == 0, f"{name}: exit {code} after SIGTERM"
        finally:
            for proc in procs:
                if proc.poll() is None:
                    stop_process(proc)
