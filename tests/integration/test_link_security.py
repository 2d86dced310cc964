"""Attacks on the split deployment's link and faults of the link, during one real landing.

The landing is a split one over mutual TLS, through a relay in test code that adds the
faults a real flight would meet, in that order: a 3 s stall right after take-off
(searching: the drone holds, nothing reaches the detector), then 200 ms delay with
100 ms jitter under a 2 Mbit/s cap until the pad is tracked (the detection arrives late
and the tracker catches up), then a reset of the connection while tracking (the landing
goes on on board; the air router reconnects). The landing completes on the pad; the
bridge rejects no command and flies only what the on-board ibvs computed, since
velocity commands never cross the link.

All through the same flight, a process on the ground side connects to the ground
router's link endpoint with no certificate, with one from another CA, in plain TCP,
and with a ``viewer`` and a ``ground`` certificate of the right CA, and tries to
publish cmd/emergency, cmd/takeoff and cmd/velocity and to receive camera/image and
track. Nothing reaches the drone or
the attacker, and every refusal is in a router's log. The relay scans every byte of the
link for keys and schema names. One flight (a module fixture) serves both tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass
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
from services.bench.linkrelay import LinkRelay, find_in_clear
from services.common import certs
from services.common.procs import free_tcp_port
from services.common.runner import ZenohNode
from services.common.zenoh_config import TlsFiles, build_config
from services.launch import (
    AIR_SERVICES,
    Observer,
    RunOptions,
    client_node,
    split,
    truth_errors,
    wait_alive,
)

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]

MARK_SEQ = 777_000_777  # the attackers' velocity commands carry it (plus their index)
REASON = "attack"  # their other commands' reason starts with it (then their role)
ROLES = ("viewer", "ground")
ATTACK_KEYS = ("cmd/emergency", "cmd/takeoff", "cmd/velocity")
SECRET_KEYS = ("camera/image", "track")
#: What must never be readable on the link: key chunks and schema names.
NEEDLES = (
    b"helipad",
    b"bebop1",
    b"camera/",
    b"cmd/",
    b"detection",
    b"Detection",
    b"BridgeStatus",
    b"VelocityCommand",
)


def _tls_config(endpoint: str, tls: dict[str, Any] | None) -> zenoh.Config:
    config = build_config(mode="client", connect=[endpoint], multicast_scouting=False, env={})
    if tls is not None:
        config.insert_json5("transport/link/tls", json.dumps(tls))
    return config


def _role_config(endpoint: str, tls: TlsFiles) -> zenoh.Config:
    """A client of ``endpoint`` presenting the certificate ``tls``."""
    return build_config(
        mode="client", connect=[endpoint], multicast_scouting=False, env={}, tls=tls
    )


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
        self.attempts = 0
        self.seq = MARK_SEQ + ROLES.index(role)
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
        self.attempts += 1
        self.pubs["cmd/emergency"].put(EmergencyCommand(now, f"{REASON} {self.role}"))
        self.pubs["cmd/takeoff"].put(TakeoffCommand(now, f"{REASON} {self.role}"))
        self.pubs["cmd/velocity"].put(VelocityCommand(now, self.seq, 1.0, 0.0, -1.0, 0.0))


@dataclass
class Flight:
    """What the one split landing under faults and attacks showed (the tests below read it)."""

    refused: dict[str, bool]
    phases: dict[str, float]
    search_during_stall: int
    landed: bool
    status: BridgeStatus | None
    pos_err_m: float | None
    dropped: int
    connections: int
    hostile: dict[str, int]
    hostile_by_role: dict[str, dict[str, int]]
    attempts: dict[str, int]
    stolen: dict[str, dict[str, int]]
    control: dict[str, int]
    cli_out: dict[str, tuple[int, str]]
    ground_log: str
    air_log: str
    seen: bytes  # what the relay saw, both ways
    up_total: int
    down_total: int


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """One split landing over mutual TLS through the relay, under the faults and attacks."""
    tmp_path = tmp_path_factory.mktemp("link")
    run_certs = certs.make_run_certs(tmp_path / "certs")
    rogue = certs.make_run_certs(tmp_path / "rogue")  # another CA, the same role names
    link_port = free_tcp_port()
    opts = RunOptions(
        seed=6,
        stats_file=str(tmp_path / "stats.json"),
        certs_dir=str(run_certs),
        link_port=link_port,
    )
    link = f"tls/127.0.0.1:{link_port}"
    ca = str(run_certs / "ca.pem")

    def role_tls(directory: Path, role: str) -> TlsFiles:
        f = certs.files(directory, role)
        return TlsFiles(str(f.cert), str(f.key), ca)

    refused: dict[str, bool] = {}
    phases: dict[str, float] = {}
    with (
        LinkRelay(link_port, seed=6) as relay,
        split(opts, tmp_path / "logs", link_connect=f"tls/127.0.0.1:{relay.port}") as (
            stack,
            air,
            ground,
        ),
    ):
        # Refused at connect: no certificate, another CA's, plain TCP to the TLS port.
        refused["no certificate"] = not _opens(_tls_config(link, {"root_ca_certificate": ca}))
        refused["another CA's certificate (operator)"] = not _opens(
            _role_config(link, role_tls(rogue, "operator"))
        )
        refused["plain TCP"] = not _opens(_tls_config(f"tcp/127.0.0.1:{link_port}", None))
        with (
            client_node(air, "observer", opts.vehicle) as node,
            client_node(ground, "groundspy", opts.vehicle) as spy,
            ZenohNode.open(
                "viewer-attacker", opts.vehicle, _role_config(link, role_tls(run_certs, "viewer"))
            ) as viewer_node,
            ZenohNode.open(
                "ground-attacker", opts.vehicle, _role_config(link, role_tls(run_certs, "ground"))
            ) as ground_node,
        ):
            searched = spy.subscribe_raw("helipad/*/camera/search", depth=256, label="search")
            # On board: what arrives on the keys the attackers publish.
            onboard = {k: node.subscribe_raw(key_expr(k), depth=512, label=k) for k in ATTACK_KEYS}
            attackers = [Attacker(viewer_node, "viewer"), Attacker(ground_node, "ground")]
            observer = Observer(node)
            wait_alive(node, (*AIR_SERVICES, "detector"), stack)
            # helipad cmd over the link, before the faults start (a stalled link would time
            # them out): an operator reads the status; a viewer's hover is dropped (never
            # acknowledged), so the drone takes off and lands.
            cli = {
                who: subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "services.cli",
                        "cmd",
                        action,
                        "--timeout",
                        "4",
                        "--connect",
                        link,
                        *role_tls(run_certs, who).argv(),
                    ],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    cwd=REPO,
                )
                for who, action in (("operator", "status"), ("viewer", "hover"))
            }
            cli_out = {who: (p.wait(60), p.communicate()[0].decode()) for who, p in cli.items()}
            observer.take_off(stack)
            # The faults in the order a real flight would meet them: a 3 s stall right
            # after take-off (searching), then delay, jitter and a cap until the pad is
            # tracked, then a reset while tracking.
            t0 = time.monotonic()
            relay.faults.stall_until = t0 + 3.0
            phases["stall"] = t0
            state = {"tracking": 0, "search_during_stall": 0, "attacked": 0.0}

            def on_tick(obs: Observer) -> None:
                now = time.monotonic()
                if now - state["attacked"] >= 0.2:  # all through the flight
                    state["attacked"] = now
                    for a in attackers:
                        a.attack()
                if "stalled" not in phases and now >= t0 + 0.5:  # what was in flight is in
                    state["search_during_stall"] = -searched.counters.received
                    phases["stalled"] = now
                if "stall-end" not in phases and now >= relay.faults.stall_until - 0.3:
                    state["search_during_stall"] += searched.counters.received  # before the flush
                    phases["stall-end"] = now
                if "delay" not in phases and now >= relay.faults.stall_until:
                    relay.faults.delay_s, relay.faults.jitter_s = 0.2, 0.1
                    relay.faults.rate_bps = 2e6
                    phases["delay"] = now
                tracking = obs.last_track is not None and obs.last_track.status == "tracking"
                state["tracking"] = state["tracking"] + 1 if tracking else 0
                if "delay" in phases and "reset" not in phases and state["tracking"] >= 15:
                    relay.faults.delay_s = relay.faults.jitter_s = relay.faults.rate_bps = 0
                    relay.reset()
                    phases["reset"] = now

            landed = observer.until_landed(stack, 90, on_tick=on_tick)
            status = observer.wait_status(lambda s: s.flying_state == "landed", 2.0)
            pos_err, _ = truth_errors(observer.obs.truth)
            arrived = {k: [bytes(s.payload) for s in sub.drain()] for k, sub in onboard.items()}
            hostile = {k: sum(_from_attacker(raw) for raw in got) for k, got in arrived.items()}
            hostile_by_role = {
                role: {
                    k: sum(_from_attacker(raw, role) for raw in got) for k, got in arrived.items()
                }
                for role in ROLES
            }
            attempts = {a.role: a.attempts for a in attackers}
            stolen = {
                a.role: {k: s.counters.received for k, s in a.secret.items()} for a in attackers
            }
            control = {a.role: len(a.control.drain()) for a in attackers}
            dropped = observer.obs.dropped()
        reconnect_deadline = time.monotonic() + 15
        while relay.connections < 2 and time.monotonic() < reconnect_deadline:
            time.sleep(0.1)
        ground_log = stack.find("ground-router").log()
        air_log = stack.find("air-router").log()
    return Flight(
        refused,
        phases,
        int(state["search_during_stall"]),
        landed,
        status,
        pos_err,
        dropped,
        relay.connections,
        hostile,
        hostile_by_role,
        attempts,
        stolen,
        control,
        cli_out,
        ground_log,
        air_log,
        bytes(relay.up.data) + bytes(relay.down.data),
        relay.up.total,
        relay.down.total,
    )


@pytest.mark.timeout(240)  # the first of the two makes the flight
def test_link_attacks_are_refused_and_the_landing_completes(flight: Flight) -> None:
    assert flight.refused == dict.fromkeys(flight.refused, True), flight.refused
    assert flight.landed, "the landing did not complete under attack"
    status = flight.status
    assert isinstance(status, BridgeStatus) and status.safety_state != "emergency"
    assert flight.hostile == dict.fromkeys(ATTACK_KEYS, 0), f"on board: {flight.hostile}"
    assert flight.stolen == {
        "viewer": dict.fromkeys(SECRET_KEYS, 0),
        "ground": dict.fromkeys(SECRET_KEYS, 0),
    }, flight.stolen
    assert all(n > 0 for n in flight.control.values()), (
        f"the attackers' sessions were dead: {flight.control}"
    )
    cli_out, ground_log, air_log = flight.cli_out, flight.ground_log, flight.air_log
    assert cli_out["operator"][0] == 0 and '"safety_state"' in cli_out["operator"][1], cli_out
    assert cli_out["viewer"][0] == 1 and '"acknowledged": false' in cli_out["viewer"][1], cli_out
    # Each refusal is in a router's log.
    assert (
        "peer sent no certificates" in ground_log
        or "NoCertificatesPresented" in ground_log
        or "CertificateRequired" in ground_log
    ), "no-certificate refusal not logged"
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
    assert flight.up_total > 5_000 and flight.down_total > 1_000, (
        flight.up_total,
        flight.down_total,
    )
    clear = find_in_clear(flight.seen, NEEDLES)
    assert clear == dict.fromkeys(NEEDLES, 0), clear


@pytest.mark.timeout(240)
def test_landing_completes_through_a_stall_delay_jitter_cap_and_reset(flight: Flight) -> None:
    phases, status = flight.phases, flight.status
    assert set(phases) == {"stall", "stalled", "stall-end", "delay", "reset"}, phases
    assert flight.search_during_stall == 0, "search frames crossed a stalled link"
    assert flight.landed and flight.pos_err_m is not None and flight.pos_err_m < 0.15, (
        flight.landed,
        flight.pos_err_m,
    )
    # The bridge rejects no command (none out of order) and flies only what the on-board
    # ibvs computed: velocity commands never cross the link.
    assert status is not None and status.commands_rejected == 0
    assert flight.connections >= 2, "the air router did not reconnect after the reset"
    delayed_s = phases["reset"] - phases["delay"]
    print(
        f"touchdown error {flight.pos_err_m} m; delay/jitter/cap phase {delayed_s:.1f} s "
        f"(to 15 tracked frames); frames dropped by the tracker {flight.dropped}; bridge "
        f"latency p50 {status.latency_p50_ms} p95 {status.latency_p95_ms} p99 "
        f"{status.latency_p99_ms} ms"
    )


def _from_attacker(raw: bytes, role: str | None = None) -> bool:
    """Whether an on-board payload is an attacker's (``role``'s, or any), by its marks."""
    roles = ROLES if role is None else (role,)
    return any(
        f"{REASON} {r}".encode() in raw
        or b"\xce" + (MARK_SEQ + ROLES.index(r)).to_bytes(4, "big") in raw  # msgpack uint32
        for r in roles
    )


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
        config = build_config(
            mode="client", connect=[f"tcp/127.0.0.1:{relay.port}"], multicast_scouting=False, env={}
        )
        with zenoh.open(config) as session:
            session.put(key_expr("cmd/emergency"), encode(EmergencyCommand(1, REASON)))
            time.sleep(0.3)
    clear = find_in_clear(bytes(relay.up.data), NEEDLES)
    assert clear[b"helipad"] > 0 and clear[b"cmd/"] > 0, clear


NO_CERT_LOGGED = ("peer sent no certificates", "NoCertificatesPresented", "CertificateRequired")
ROGUE_CA_LOGGED = ("UnknownIssuer", "BadSignature")


def attack_matrix(flight: Flight) -> list[tuple[str, str, str]]:
    """(who, tries, outcome) rows, every outcome read from what the flight recorded."""
    g, a = flight.ground_log, flight.air_log

    def logged(found: bool) -> str:
        return "refusal logged" if found else "NOT LOGGED"

    connect_log = {
        "no certificate": logged(any(p in g for p in NO_CERT_LOGGED)),
        "another CA's certificate (operator)": logged(any(p in g for p in ROGUE_CA_LOGGED)),
        "plain TCP": "no log needed (no TLS handshake)",
    }
    rows = [
        (
            who,
            "connect to the link endpoint",
            f"{'refused' if ok else 'CONNECTED'}; {connect_log[who]}",
        )
        for who, ok in flight.refused.items()
    ]
    for role in ROLES:
        for key in ATTACK_KEYS:
            reached = flight.hostile_by_role[role][key]
            rows.append(
                (
                    role,
                    f"publish {key} ({flight.attempts[role]} times)",
                    f"{reached} reached the drone; "
                    + logged(_refusal(g, role, "Put (ingress)", key)),
                )
            )
        for key in SECRET_KEYS:
            if role == "viewer":
                how = logged(_refusal(g, role, "Declare/Undeclare Subscriber (ingress)", key))
            else:  # may subscribe; the air router withholds the samples
                how = "withheld by the air router, " + logged(
                    _refusal(a, role, "Put (egress)", key)
                )
            rows.append((role, f"subscribe {key}", f"{flight.stolen[role][key]} samples; {how}"))
        rows.append((role, "subscribe state (control)", f"{flight.control[role]} samples"))
    for who, (code, out) in flight.cli_out.items():
        what = "helipad cmd status" if who == "operator" else "helipad cmd hover"
        answer = "answered" if '"safety_state"' in out else "not answered"
        if who == "viewer":
            answer = "acknowledged" if '"acknowledged": true' in out else "never acknowledged"
        rows.append((who, what, f"exit {code}, {answer}"))
    clear = find_in_clear(flight.seen, NEEDLES)
    rows.append(
        (
            "relay on the link",
            f"read keys and schema names in {flight.up_total + flight.down_total} bytes",
            f"{sum(clear.values())} found",
        )
    )
    err = "-" if flight.pos_err_m is None else f"{100 * flight.pos_err_m:.1f} cm"
    rows.append(("(the drone)", "land under all of it", f"landed: {flight.landed}, error {err}"))
    return rows


def format_matrix(rows: list[tuple[str, str, str]]) -> str:
    lines = ["| who | tries | outcome |", "|---|---|---|"]
    return "\n".join([*lines, *(f"| {w} | {t} | {o} |" for w, t, o in rows)])


def test_the_attack_matrix_shows_every_attempt_refused(
    flight: Flight, tmp_path_factory: pytest.TempPathFactory
) -> None:
    # The matrix of the flight above, printed (pytest -s) and written beside its logs.
    rows = attack_matrix(flight)
    table = format_matrix(rows)
    path = tmp_path_factory.getbasetemp() / "attack-matrix.md"
    path.write_text(table + "\n", encoding="utf-8")
    print(f"\n{table}\n(written to {path})")
    outcomes = [o for _, _, o in rows]
    assert not any("CONNECTED" in o or "NOT LOGGED" in o for o in outcomes), table
    assert all(
        o.startswith("0 ")
        for w, t, o in rows
        if t.startswith(("publish", "subscribe c", "subscribe t"))
    ), table
