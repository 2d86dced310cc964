"""The routers' access control, generated from the link roles.

``schemas.link.LINK_ROLES`` says what each role (a certificate's common name) may send
and receive across the link; this module turns it into Zenoh ``access_control`` blocks:

* air router (secure): default deny. Its on-board clients (plain TCP on loopback, the
  one trust zone) may do anything; the ground station's router (TLS, common name
  ``ground``) may publish only what the ground side sends (detection and the operator's
  commands) and receives only what the air side sends.
* ground router (secure): default deny. The air router, ground services, operators and
  viewers (TLS) each get exactly their row of the table; a process on the ground
  station's own loopback (plain TCP: the detector, the recorder) gets the ground row.
* air router over plain TCP (``helipad up --split --insecure``): the ground router is
  named by its Zenoh id, which anyone can claim; default allow, and the keys outside
  the air row denied on that face.

Publications are the gate. Subscriptions between routers may be any ``helipad/**``
expression (the recorder subscribes to ``helipad/<vehicle>/**``), since a
subscription moves no data; an operator or viewer may subscribe only to its own keys.
``python -m services.router.acl air|ground`` prints a block for the config files
(``config/*-router.json5``; a test pins them to this output).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any

from schemas.keys import KEYS, ROOT
from schemas.link import LinkRole, link_role

PUBLISH = ["put", "delete"]
SUBSCRIBE = ["declare_subscriber"]
LIVELINESS = ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"]
EVERYTHING = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
ANY_HELIPAD = f"{ROOT}/**"
ALIVE = f"{ROOT}/*/alive/*"
#: The ground router's Zenoh id (``--insecure`` only: the air router names it by it).
GROUND_ZID = "a1b2c3d4e5f60001"


def keys(names: Sequence[str]) -> list[str]:
    """Key expressions of every vehicle for key-table names."""
    return [f"{ROOT}/*/{name}" for name in names]


def _rule(
    rule_id: str,
    flows: Sequence[str],
    messages: Sequence[str],
    key_exprs: Sequence[str],
    permission: str = "allow",
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": permission,
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def _face_rules(
    prefix: str, role: LinkRole, *, sends_to_face: Sequence[str], any_subscription: bool
) -> list[dict[str, Any]]:
    """Rules for one face: it publishes ``role.sends``, receives ``sends_to_face``."""
    rules = []
    if role.sends:
        rules.append(_rule(f"{prefix}-publish", ["ingress"], PUBLISH, keys(role.sends)))
    if sends_to_face:
        rules.append(_rule(f"{prefix}-receive", ["egress"], PUBLISH, keys(sends_to_face)))
    subscribable = [ANY_HELIPAD] if any_subscription else keys(role.receives)
    if subscribable:
        rules.append(_rule(f"{prefix}-subscribe", ["ingress"], SUBSCRIBE, subscribable))
    # Declarations towards the face (who is subscribed to what) carry no data.
    rules.append(_rule(f"{prefix}-declarations", ["egress"], SUBSCRIBE, [ANY_HELIPAD]))
    rules.append(_rule(f"{prefix}-liveliness", ["ingress", "egress"], LIVELINESS, [ALIVE]))
    return rules


def air_acl() -> dict[str, Any]:
    """The air router's access control (TLS link, default deny)."""
    air = link_role("air")
    # The ground router speaks for every ground role: it may send what the air receives.
    ground_side = LinkRole("ground-station", air.receives, air.sends, "the ground router")
    onboard = _rule("onboard-all", ["ingress", "egress"], EVERYTHING, ["**"])
    link = _face_rules(
        "ground-station", ground_side, sends_to_face=air.sends, any_subscription=True
    )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [onboard, *link],
        "subjects": [
            {"id": "onboard", "link_protocols": ["tcp"]},
            {"id": "ground-station", "cert_common_names": ["ground"], "link_protocols": ["tls"]},
        ],
        "policies": [
            {"id": "onboard", "rules": ["onboard-all"], "subjects": ["onboard"]},
            _policy("ground-station", link),
        ],
    }


def ground_acl() -> dict[str, Any]:
    """The ground router's access control (every face TLS, default deny)."""
    rules: list[dict[str, Any]] = []
    subjects, policies = [], []
    for name in ("air", "ground", "operator", "viewer"):
        role = link_role(name)
        face_rules = _face_rules(
            name, role, sends_to_face=role.receives, any_subscription=name in ("air", "ground")
        )
        rules += face_rules
        subjects.append({"id": name, "cert_common_names": [name], "link_protocols": ["tls"]})
        policies.append(_policy(name, face_rules))
    # The ground station's own services on its loopback (plain TCP): the ground role.
    subjects.append({"id": "ground-local", "link_protocols": ["tcp"]})
    policies[1]["subjects"].append("ground-local")
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def air_acl_insecure(ground_zid: str = GROUND_ZID) -> dict[str, Any]:
    """The air router's rules over plain TCP: deny what the air row does not allow."""
    air = link_role("air")
    table = [spec.name for spec in KEYS]
    rules = [
        _rule(
            "not-from-ground",
            ["ingress"],
            PUBLISH,
            keys([k for k in table if k not in air.receives]),
            "deny",
        ),
        _rule(
            "not-to-ground",
            ["egress"],
            PUBLISH,
            keys([k for k in table if k not in air.sends]),
            "deny",
        ),
    ]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": [{"id": "ground-station", "zids": [ground_zid]}],
        "policies": [_policy("ground-station", rules)],
    }


def _policy(subject: str, rules: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {"id": subject, "rules": [r["id"] for r in rules], "subjects": [subject]}


def main(argv: Sequence[str] | None = None) -> int:
    """Print the access-control block of ``air``, ``ground`` or ``air-insecure`` as JSON."""
    args = list(sys.argv[1:] if argv is None else argv)
    makers = {"air": air_acl, "ground": ground_acl, "air-insecure": air_acl_insecure}
    if len(args) != 1 or args[0] not in makers:
        print(f"usage: python -m services.router.acl {{{','.join(makers)}}}", file=sys.stderr)
        return 2
    print(json.dumps(makers[args[0]](), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
