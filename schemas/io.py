"""The service table: what each service subscribes to, what steps it, what it publishes.

One row per service, beside the key table (:mod:`schemas.keys`) whose names it uses.
The shared runner subscribes a service to its ``inputs`` in the order listed and, each
time it wakes, hands the pending messages to the service's ``on_<input>`` methods in
that order (state before the message that steps on it). The launcher takes the
module and the side of a split deployment from here, replay takes what to feed and
what to compare, and the link rules (:mod:`schemas.link`) are built from it. Nothing
else lists them.

An input with ``steps`` may publish when it is handled; the others only update what
the service knows. An input with a ``setting`` is subscribed only when that setting
(not a default) asks for it; a service whose settings change its inputs says which
it takes with an ``inputs()`` method (the detector reading raw frames instead of
search frames). :data:`ALL_KEYS` stands for every key of the vehicle,
received undecoded with its receive time (the recorder).
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.keys import spec_for

#: Depth of a latest-value input: a newer message replaces an unread one.
LATEST = 1
#: An input that never drops (the recorder's): the queue grows while the service lags.
UNBOUNDED = 0
#: The input name meaning "every key of the vehicle, undecoded" (``helipad/<vehicle>/**``).
ALL_KEYS = "**"
#: Where a service can run in a split deployment.
AIR, GROUND = "air", "ground"


@dataclass(frozen=True)
class Input:
    """One subscription of a service.

    Attributes
    ----------
    name : str
        Key-table name (``"camera/image"``) or :data:`ALL_KEYS`.
    depth : int
        :data:`LATEST` (newest only), N > 1 (bounded FIFO, oldest dropped when full),
        or :data:`UNBOUNDED`.
    steps : bool
        Handling it may publish (the service's step); False: it only updates state.
    setting : str
        The setting, not a default one, that turns this input on ("" when the default
        settings subscribe it).
    """

    name: str
    depth: int = LATEST
    steps: bool = False
    setting: str = ""

    def __post_init__(self) -> None:
        if self.name != ALL_KEYS:
            spec_for(self.name)  # a name outside the key table is a typo
        if not isinstance(self.depth, int) or self.depth < 0:
            raise ValueError(f"depth: must be an int >= 0, got {self.depth!r}")

    @property
    def handler(self) -> str:
        """The service method that takes it: ``on_`` + the name with '/' as '_'."""
        return "on_sample" if self.name == ALL_KEYS else "on_" + self.name.replace("/", "_")


@dataclass(frozen=True)
class ServiceIO:
    """One row of the service table.

    Attributes
    ----------
    name : str
        Service name (its liveliness token, log name and launcher name).
    module : str
        The module ``python -m`` runs.
    inputs : tuple of Input
        Subscriptions, in the order the runner hands pending messages over.
    outputs : tuple of str
        Key-table names it publishes.
    side : str
        Where a split deployment runs it: :data:`AIR` (on the drone's router) or
        :data:`GROUND` (on the ground station's); without a split every service shares
        one router.
    periodic : bool
        Also acts on its own clock (the bridge's command loop), not only on input.
    description : str
        One line for humans.
    """

    name: str
    module: str
    inputs: tuple[Input, ...]
    outputs: tuple[str, ...]
    side: str
    periodic: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        for name in self.outputs:
            spec_for(name)
        names = [i.name for i in self.inputs]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: an input is listed twice: {names}")
        if self.side not in (AIR, GROUND):
            raise ValueError(f"{self.name}: side must be {AIR!r} or {GROUND!r}, got {self.side!r}")

    @property
    def triggers(self) -> tuple[str, ...]:
        """The inputs whose handling may publish (empty: periodic or publishes nothing)."""
        return tuple(i.name for i in self.inputs if i.steps)

    def input(self, name: str) -> Input:
        """The input row of key ``name``."""
        for i in self.inputs:
            if i.name == name:
                return i
        raise ValueError(
            f"{self.name}: {name!r} is not among its inputs {[i.name for i in self.inputs]}"
        )


_COMMANDS = ("cmd/takeoff", "cmd/hover", "cmd/resume", "cmd/land", "cmd/emergency")

SERVICES: tuple[ServiceIO, ...] = (
    ServiceIO(
        "bebop_bridge",
        "services.bebop_bridge",
        # Velocity first: a turn's velocity commands are judged before its other commands.
        (
            Input("cmd/velocity", 8),
            *(Input(c, 8) for c in _COMMANDS),
            Input("track", 4, setting="mavlink_mode=target"),
        ),
        (
            "camera/video",
            "camera/image",
            "camera/info",
            "altitude",
            "state",
            "bridge/status",
            "sim/truth",
        ),
        AIR,
        periodic=True,
        description="owns the vehicle: sensors out, commands through the safety gate",
    ),
    ServiceIO(
        "tracker",
        "services.tracker",
        (Input("detection", 8, steps=True), Input("camera/image", LATEST, steps=True)),
        ("track", "camera/search"),
        AIR,
        description="Median Flow between detections; search frames while lost",
    ),
    ServiceIO(
        "detector",
        "services.detector",
        (
            Input("camera/info", LATEST, setting="altitude_hint"),
            Input("altitude", LATEST, setting="altitude_hint"),
            Input("camera/search", LATEST, steps=True),
            Input("camera/image", LATEST, steps=True, setting="source=image"),
        ),
        ("detection",),
        GROUND,
        description="finds the pad in a search frame",
    ),
    ServiceIO(
        "ibvs",
        "services.ibvs",
        (
            Input("camera/info", LATEST),
            Input("state", 16),
            Input("altitude", 32, steps=True),
            Input("track", 4, steps=True),
        ),
        ("cmd/velocity", "ibvs/status", "cmd/land"),
        AIR,
        description="4-DOF visual servo and the landing phases",
    ),
    ServiceIO(
        "recorder",
        "services.recorder",
        (Input(ALL_KEYS, UNBOUNDED),),
        (),
        GROUND,
        periodic=True,  # flushes the open chunk when the bus is quiet
        description="every key of the vehicle to an MCAP file",
    ),
    ServiceIO(
        "viz",
        "services.viz",
        (
            Input("camera/image", LATEST),
            Input("camera/search", 2),
            Input("detection", 4),
            Input("track", 4),
            Input("ibvs/status", 64),
            Input("cmd/velocity", 64),
            Input("altitude", 64),
            Input("state", 4),
            Input("sim/truth", 4),  # the simulated pose; it never crosses a split link
        ),
        (),
        GROUND,  # it shows what crosses the link
        description="the viewing channels, live to Foxglove over WebSocket",
    ),
)

_BY_NAME = {row.name: row for row in SERVICES}


def service_io(name: str) -> ServiceIO:
    """The :data:`SERVICES` row of service ``name``."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"service: unknown {name!r}; known: {sorted(_BY_NAME)}") from None


def published_by(*services: str) -> tuple[str, ...]:
    """Every key the named services publish, in table order, each once."""
    out: list[str] = []
    for name in services:
        out += [k for k in service_io(name).outputs if k not in out]
    return tuple(out)


def consumers_of(key: str) -> tuple[str, ...]:
    """The services that subscribe to key ``key`` (the recorder's wildcard included)."""
    spec_for(key)
    return tuple(row.name for row in SERVICES if any(i.name in (key, ALL_KEYS) for i in row.inputs))


def _input_text(i: Input) -> str:
    depth = {UNBOUNDED: "unbounded", LATEST: "latest"}.get(i.depth, str(i.depth))
    flags = ("*" if i.steps else "") + (f" [{i.setting}]" if i.setting else "")
    return f"{i.name}({depth}){flags}"


def table_text() -> str:
    """The table as plain text, one service a line: side, inputs in handling order
    (depth; ``*`` steps; ``[setting]`` when a non-default setting turns it on), outputs."""
    lines = []
    for row in SERVICES:
        ins = ", ".join(_input_text(i) for i in row.inputs)
        outs = ", ".join(row.outputs) or "-"
        tick = " +tick" if row.periodic else ""
        lines.append(f"{row.name:<12} {row.side:<6} in: {ins}{tick}\n{'':<19} out: {outs}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table_text())
