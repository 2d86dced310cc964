"""The routers' link rules: generated from schemas.link.LINK_ROLES, pinned to config/.

An evaluator of Zenoh's default-deny rules (allow when an allow rule of a policy naming
the subject lists the flow, the message and a key expression including the key) checks
each role's rights key by key against the table, so the rules are checked against the
table, not against themselves.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from schemas.keys import KEYS
from schemas.link import (
    LINK_ROLES,
    OPERATOR_COMMANDS,
    STATUS_KEYS,
    build_link_roles,
    link_role,
)
from services.router.acl import air_acl, air_acl_insecure, ground_acl

CONFIG = Path(__file__).resolve().parents[2] / "config"
ONBOARD_ONLY = {s.name for s in KEYS if not s.crosses_link}
TABLE = [s.name for s in KEYS]


def _includes(pattern: str, key: str) -> bool:
    """Key-expression inclusion for the patterns the generator uses (``*`` one chunk, ``**``)."""
    p, k = pattern.split("/"), key.split("/")
    if p and p[-1] == "**":
        return len(k) >= len(p) - 1 and all(a in ("*", b) for a, b in zip(p[:-1], k, strict=False))
    return len(p) == len(k) and all(a in ("*", b) for a, b in zip(p, k, strict=True))


def allowed(acl: dict[str, Any], subject: str, flow: str, message: str, key: str) -> bool:
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        if subject not in policy["subjects"]:
            continue
        for rule in (rules[r] for r in policy["rules"]):
            if (
                rule["permission"] == "allow"
                and flow in rule["flows"]
                and message in rule["messages"]
                and any(_includes(p, key) for p in rule["key_exprs"])
            ):
                return True
    return False


def _key(name: str) -> str:
    return f"helipad/bebop1/{name}"


@pytest.mark.parametrize("side", ["air", "ground"])
def test_router_config_files_hold_the_generated_rules_and_mutual_tls(side):
    config = zenoh.Config.from_file(str(CONFIG / f"{side}-router.json5"))
    normalised = zenoh.Config()  # Zenoh's own reading of the generated block (nulls filled)
    normalised.insert_json5(
        "access_control", json.dumps(air_acl() if side == "air" else ground_acl())
    )
    generated = json.loads(normalised.get_json("access_control"))
    assert json.loads(config.get_json("access_control")) == generated, (
        f"regenerate: python -m services.router.acl {side}"
    )
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    link = "connect/endpoints" if side == "air" else "listen/endpoints"
    endpoints = json.loads(config.get_json(link))
    assert [e for e in endpoints if not e.startswith("tcp/127.0.0.1:")] and all(
        e.startswith("tls/") for e in endpoints if not e.startswith("tcp/127.0.0.1:")
    )


def test_the_table_roles_keep_the_onboard_keys_on_board_and_the_operator_minimal():
    for role in LINK_ROLES:
        for key in (*role.sends, *role.receives):
            assert key in TABLE and key not in ONBOARD_ONLY, (role.name, key)
    assert set(link_role("operator").sends) == {
        "cmd/hover",
        "cmd/land",
        "cmd/resume",
        "cmd/emergency",
    }
    assert set(OPERATOR_COMMANDS) == set(link_role("operator").sends)
    assert set(link_role("operator").receives) == set(STATUS_KEYS)
    assert link_role("viewer").sends == ()
    assert link_role("ground").sends == ("detection",)
    # What the ground side may send, the drone takes; what the drone sends, the ground gets.
    ground_side = {k for r in ("ground", "operator") for k in link_role(r).sends}
    assert ground_side == set(link_role("air").receives)
    assert set(link_role("air").sends) <= set(link_role("ground").receives)
    assert "cmd/takeoff" not in link_role("air").receives  # take-off is never from the ground


def test_what_the_ground_sends_follows_the_service_table():
    # A ground-side service publishing a key that may cross: the ground sends it, the air
    # takes it and no longer sends it; one publishing an on-board key changes nothing.
    from dataclasses import replace

    from schemas.io import AIR, GROUND, SERVICES

    moved = tuple(replace(r, side=GROUND) if r.name == "ibvs" else r for r in SERVICES)
    roles = {r.name: r for r in build_link_roles(moved)}
    assert roles["ground"].sends == ("detection", "ibvs/status", "cmd/land")
    receives = roles["air"].receives
    assert set(receives) == {"detection", "ibvs/status", *OPERATOR_COMMANDS}
    assert len(receives) == len(set(receives))  # cmd/land once
    assert not {"ibvs/status", "cmd/land"} & set(roles["air"].sends)
    assert "cmd/velocity" not in roles["ground"].sends  # on board only, whoever publishes it
    # The detector moved on board: nothing of a service's own comes from the ground.
    aboard = tuple(replace(r, side=AIR) if r.name == "detector" else r for r in SERVICES)
    roles = {r.name: r for r in build_link_roles(aboard)}
    assert roles["ground"].sends == ()
    assert roles["air"].receives == OPERATOR_COMMANDS
    assert build_link_roles() == LINK_ROLES


@pytest.mark.parametrize("role", ["air", "ground", "operator", "viewer"])
def test_ground_router_gives_each_role_exactly_its_row(role):
    acl, row = ground_acl(), link_role(role)
    for name in TABLE:
        key = _key(name)
        assert allowed(acl, role, "ingress", "put", key) == (name in row.sends), name
        assert allowed(acl, role, "egress", "put", key) == (name in row.receives), name
    for name in ONBOARD_ONLY:
        for flow in ("ingress", "egress"):
            assert not allowed(acl, role, flow, "put", _key(name))


@pytest.mark.parametrize("role", ["operator", "viewer"])
def test_operators_and_viewers_may_subscribe_only_to_their_keys(role):
    acl, row = ground_acl(), link_role(role)
    for name in TABLE:
        assert allowed(acl, role, "ingress", "declare_subscriber", _key(name)) == (
            name in row.receives
        ), name
    assert not allowed(acl, role, "ingress", "declare_subscriber", "helipad/bebop1/**")


def test_ground_local_services_get_the_ground_row_and_nobody_else_anything():
    acl = ground_acl()
    for name in TABLE:
        assert allowed(acl, "ground-local", "ingress", "put", _key(name)) == (name == "detection")
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["ground-local"]["link_protocols"] == ["tcp"]
    assert all(
        subjects[r]["cert_common_names"] == [r] for r in ("air", "ground", "operator", "viewer")
    )


def test_air_router_takes_only_the_air_row_from_the_ground_and_everything_on_board():
    acl, air = air_acl(), link_role("air")
    for name in TABLE:
        key = _key(name)
        assert allowed(acl, "ground-station", "ingress", "put", key) == (name in air.receives)
        assert allowed(acl, "ground-station", "egress", "put", key) == (name in air.sends)
        assert allowed(acl, "onboard", "ingress", "put", key)
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["ground-station"] == {
        "id": "ground-station",
        "cert_common_names": ["ground"],
        "link_protocols": ["tls"],
    }
    assert subjects["onboard"]["link_protocols"] == ["tcp"]


def test_insecure_air_rules_deny_the_complement_of_the_air_row():
    acl, air = air_acl_insecure(), link_role("air")
    assert acl["default_permission"] == "allow"
    denied_in = {k for r in acl["rules"] if "ingress" in r["flows"] for k in r["key_exprs"]}
    denied_out = {k for r in acl["rules"] if "egress" in r["flows"] for k in r["key_exprs"]}
    assert denied_in == {f"helipad/*/{k}" for k in TABLE if k not in air.receives}
    assert denied_out == {f"helipad/*/{k}" for k in TABLE if k not in air.sends}
    assert {f"helipad/*/{k}" for k in ONBOARD_ONLY} <= denied_in & denied_out
