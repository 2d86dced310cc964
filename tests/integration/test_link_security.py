"""Attacks on the split deployment's link, during one real landing over mutual TLS.

A process on the ground side connects to the ground router's link endpoint with no
certificate, with one from another CA, in plain TCP, and with a ``viewer`` and a
``ground`` certificate of the right CA, and tries to publish cmd/emergency, cmd/takeoff
and cmd/velocity and to receive camera/image and track. Nothing reaches the drone or
the attacker, the landing completes, and every refusal is in a router's log. The link
runs through a relay in test code that scans every byte for keys and schema names.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from schemas import (
    BridgeStatus,
    EmergencyCommand,
    TakeoffCommand,
    VehicleState,
    VelocityCommand,
    encode,
)
from schemas.keys import key_expr
from services.common import certs
from services.common.procs import free_tcp_port
from services.common.runner import ZenohNode
from services.common.zenoh_config import TlsFiles, build_config
from services.launch import AIR_SERVICES, Observer, RunOptions, client_node, split, wait_alive
from tests.integration.linkrelay import LinkRelay, find_in_clear

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]

MARK_SEQ = 777_000_777  # the attacker's velocity commands carry it
REASON = "attack"
ATTACK_KEYS = ("cmd/emergency", "cmd/takeoff", "cmd/velocity")
SECRET_KEYS = ("camera/image", "track")
#: What must never be readable on the link: key chunks and schema names.
NEEDLES = (b"helipad", b"bebop1", b"camera/", b"cmd/", b"detection", b"Detection",
           b"BridgeStatus", b"VelocityCommand")  # fmt: skip


def _tls_config(endpoint: str, tls: dict[str, Any] | None) -> zenoh.Config:
    config = build_config(mode="client", connect=[endpoint], multicast_scouting=False, env={})
    if tls is not None:
        config.insert_json5("transport/link/tls", json.dumps(tls))
    return config


def _opens(config: zenoh.Config) -> bool:
    try:
        zenoh.open(config).close()
    except zenoh.ZError:
        return False
    return True


class Attacker:
    """A certified client of the ground router that keeps trying."""

    def __init__(self, node: ZenohNode, role: str) -> None:
        self.role = role
        self.node = node
        self.pubs = {
            "cmd/emergency": node.publisher("cmd/emergency", EmergencyCommand),
            "cmd/takeoff": node.publisher("cmd/takeoff", TakeoffCommand),
            "cmd/velocity": node.publisher("cmd/velocity", VelocityCommand),
        }
        self.secret = {k: node.subscribe_raw(key_expr(k), depth=64, label=k) for k in SECRET_KEYS}
        # Control: what the role may receive does arrive, so a zero above is the ACL's.
        self.control = node.subscribe("state", VehicleState, depth=64)

    def attack(self) -> None:
        now = time.time_ns()
        self.pubs["cmd/emergency"].put(EmergencyCommand(now, REASON))
        self.pubs["cmd/takeoff"].put(TakeoffCommand(now, REASON))
        self.pubs["cmd/velocity"].put(VelocityCommand(now, MARK_SEQ, 1.0, 0.0, -1.0, 0.0))


@pytest.mark.timeout(150)
def test_link_attacks_are_refused_and_the_landing_completes(tmp_path: Path) -> None:
    run_certs = certs.make_run_certs(tmp_path / "certs")
    rogue = certs.make_run_certs(tmp_path / "rogue")  # another CA, the same role names
    link_port = free_tcp_port()
    opts = RunOptions(seed=3, stats_file=str(tmp_path / "stats.json"), certs_dir=str(run_certs),
                      link_port=link_port)  # fmt: skip
    link = f"tls/127.0.0.1:{link_port}"
    ca = str(run_certs / "ca.pem")

    def role_tls(directory: Path, role: str) -> TlsFiles:
        f = certs.files(directory, role)
        return TlsFiles(str(f.cert), str(f.key), ca)

    refused: dict[str, bool] = {}
    with LinkRelay(link_port) as relay, split(
        opts, tmp_path / "logs", link_connect=f"tls/127.0.0.1:{relay.port}"
    ) as (stack, air, _ground):
        # Refused at connect: no certificate, another CA's, plain TCP to the TLS port.
        refused["no certificate"] = not _opens(_tls_config(link, {"root_ca_certificate": ca}))
        refused["another CA's certificate (operator)"] = not _opens(
            build_config(mode="client", connect=[link], multicast_scouting=False, env={},
                         tls=role_tls(rogue, "operator")))  # fmt: skip
        refused["plain TCP"] = not _opens(_tls_config(f"tcp/127.0.0.1:{link_port}", None))
        with (
            client_node(air, "observer", opts.vehicle) as node,
            ZenohNode.open("viewer-attacker", opts.vehicle, build_config(
                mode="client", connect=[link], multicast_scouting=False, env={},
                tls=role_tls(run_certs, "viewer"))) as viewer_node,
            ZenohNode.open("ground-attacker", opts.vehicle, build_config(
                mode="client", connect=[link], multicast_scouting=False, env={},
                tls=role_tls(run_certs, "ground"))) as ground_node,
        ):  # fmt: skip
            # On board: what arrives on the keys the attackers publish.
            onboard = {k: node.subscribe_raw(key_expr(k), depth=512, label=k)
                       for k in ATTACK_KEYS}  # fmt: skip
            attackers = [Attacker(viewer_node, "viewer"), Attacker(ground_node, "ground")]
            observer = Observer(node)
            wait_alive(node, (*AIR_SERVICES, "detector"), stack)
            observer.take_off(stack)
            # helipad cmd over the link: an operator reads the status; a viewer's hover is
            # dropped (never acknowledged), so the landing goes on.
            cli = {who: subprocess.Popen(
                [sys.executable, "-m", "services.cli", "cmd", action, "--timeout", "4",
                 "--connect", link, *role_tls(run_certs, who).argv()],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=REPO)
                for who, action in (("operator", "status"), ("viewer", "hover"))}  # fmt: skip
            last = [0.0]

            def keep_attacking(obs: Observer) -> None:
                if time.monotonic() - last[0] >= 0.2:
                    last[0] = time.monotonic()
                    for a in attackers:
                        a.attack()

            landed = observer.until_landed(stack, 60, on_tick=keep_attacking)
            status = observer.wait_status(lambda s: s.flying_state == "landed", 2.0)
            hostile = {k: _attacker_samples(sub) for k, sub in onboard.items()}
            stolen = {a.role: {k: s.counters.received for k, s in a.secret.items()}
                      for a in attackers}  # fmt: skip
            control = {a.role: len(a.control.drain()) for a in attackers}
            cli_out = {who: (p.wait(30), p.communicate()[0].decode()) for who, p in cli.items()}
        ground_log = stack.find("ground-router").log()
        air_log = stack.find("air-router").log()
    assert refused == dict.fromkeys(refused, True), refused
    assert landed, "the landing did not complete under attack"
    assert isinstance(status, BridgeStatus) and status.safety_state != "emergency"
    assert hostile == dict.fromkeys(ATTACK_KEYS, 0), f"attacker commands on board: {hostile}"
    assert stolen == {"viewer": dict.fromkeys(SECRET_KEYS, 0),
                      "ground": dict.fromkeys(SECRET_KEYS, 0)}, stolen  # fmt: skip
    assert all(n > 0 for n in control.values()), f"the attackers' sessions were dead: {control}"
    assert cli_out["operator"][0] == 0 and '"safety_state"' in cli_out["operator"][1], cli_out
    assert cli_out["viewer"][0] == 1 and '"acknowledged": false' in cli_out["viewer"][1], cli_out
    # Each refusal is in a router's log.
    assert "peer sent no certificates" in ground_log or "NoCertificatesPresented" in ground_log \
        or "CertificateRequired" in ground_log, "no-certificate refusal not logged"  # fmt: skip
    assert "UnknownIssuer" in ground_log or "BadSignature" in ground_log, "rogue CA not logged"
    for role in ("viewer", "ground"):
        for key in ATTACK_KEYS:
            assert _refusal(ground_log, role, "Put (ingress)", key), (role, key)
    for key in SECRET_KEYS:
        assert _refusal(ground_log, "viewer", "Declare/Undeclare Subscriber (ingress)", key), key
        # The ground role may subscribe to anything; the air router sends it nothing of these.
        assert _refusal(air_log, "ground", "Put (egress)", key), key
    # Nothing readable on the link, which carried the whole run (the landing needed the
    # ground's detection, so search frames went up and a detection came down through it).
    assert relay.up.total > 5_000 and relay.down.total > 1_000, (relay.up.total, relay.down.total)
    clear = find_in_clear(bytes(relay.up.data) + bytes(relay.down.data), NEEDLES)
    assert clear == dict.fromkeys(NEEDLES, 0), clear


def _attacker_samples(sub: Any) -> int:
    """Samples on an on-board subscription that an attacker sent (by their marks)."""
    n = 0
    for sample in sub.drain():
        raw = bytes(sample.payload)
        if REASON.encode() in raw or encode_mark() in raw:
            n += 1
    return n


def encode_mark() -> bytes:
    """The msgpack encoding of the attacker's velocity seq (uint32), to find it in a payload."""
    return b"\xce" + MARK_SEQ.to_bytes(4, "big")


def _refusal(log: str, role: str, action: str, key: str) -> bool:
    """Whether Zenoh's access control logged ``role`` refused ``action`` on ``key``."""
    wanted = f"is unauthorized to {action} on helipad/bebop1/{key}"
    return any(f"CertCommonName({role})" in line and wanted in line for line in log.splitlines())


def test_the_relay_scanner_finds_keys_on_a_plain_tcp_link(tmp_path: Path, processes) -> None:
    # Control for the scan above: through the same relay, plain TCP shows its keys.
    from tests.integration.conftest import start_router

    router = start_router(processes)
    port = int(router.endpoint.rsplit(":", 1)[1])
    with LinkRelay(port) as relay:
        config = build_config(mode="client", connect=[f"tcp/127.0.0.1:{relay.port}"],
                              multicast_scouting=False, env={})  # fmt: skip
        with zenoh.open(config) as session:
            session.put(key_expr("cmd/emergency"), encode(EmergencyCommand(1, REASON)))
            time.sleep(0.3)
    clear = find_in_clear(bytes(relay.up.data), NEEDLES)
    assert clear[b"helipad"] > 0 and clear[b"cmd/"] > 0, clear
