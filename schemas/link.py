"""Who may send what across the air/ground link (docs/architecture.md §6.2).

The rows are built from the key table (:mod:`schemas.keys`, which keys may cross)
and the service table (:mod:`schemas.io`, which side publishes what): the ground
role sends what the ground-side services publish and may cross, and the air role
receives it with the operator's commands. The routers' access control is generated
from these rows (``services/router/acl.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from schemas.io import GROUND, SERVICES, ServiceIO
from schemas.keys import KEYS


@dataclass(frozen=True)
class LinkRole:
    """What one role may do across the link; the role is its certificate's common name.

    ``sends`` are the keys it may publish over the link, ``receives`` those it may
    subscribe to over it; every key in them is ``crosses_link``.
    """

    name: str
    sends: tuple[str, ...]
    receives: tuple[str, ...]
    description: str


#: The status keys an operator watches.
STATUS_KEYS = ("camera/info", "altitude", "state", "bridge/status", "ibvs/status")
#: What an operator may command from the ground (take-off stays on board).
OPERATOR_COMMANDS = ("cmd/hover", "cmd/land", "cmd/resume", "cmd/emergency")
_LINK_KEYS = tuple(spec.name for spec in KEYS if spec.crosses_link)


def build_link_roles(services: Sequence[ServiceIO] = SERVICES) -> tuple[LinkRole, ...]:
    """The rows for a service table: the ground sends what its ground-side services
    publish and may cross (in key-table order), the air everything else that may."""
    ground_outputs = {k for row in services if row.side == GROUND for k in row.outputs}
    ground_sends = tuple(k for k in _LINK_KEYS if k in ground_outputs)
    return (
        LinkRole(
            "air",
            # The operator's commands too, so the ground's recorder has them.
            tuple(k for k in _LINK_KEYS if k not in ground_sends),
            (*ground_sends, *(c for c in OPERATOR_COMMANDS if c not in ground_sends)),
            "the drone's router: its on-board services' traffic",
        ),
        LinkRole("ground", ground_sends, _LINK_KEYS, "detector, recorder, displays"),
        LinkRole("operator", OPERATOR_COMMANDS, STATUS_KEYS, "hover, land, resume, emergency"),
        LinkRole("viewer", (), _LINK_KEYS, "receive only"),
    )


LINK_ROLES: tuple[LinkRole, ...] = build_link_roles()
_ROLE_BY_NAME = {role.name: role for role in LINK_ROLES}


def link_role(name: str) -> LinkRole:
    """The :data:`LINK_ROLES` row of ``name`` (``"air"``, ``"ground"``, ...)."""
    try:
        return _ROLE_BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"role: unknown {name!r}; known: {sorted(_ROLE_BY_NAME)}") from None
