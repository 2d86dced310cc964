"""The example service of docs/services.md, run through ``FakeNode``.

The walk-through's code blocks are this file's code, verbatim: a test below fails
when a block of the document is not found here, so the example cannot drift from
code that runs. The example's table row is added to ``schemas.io`` for each test
only (it is not a service of the system).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

import schemas.io
from schemas import Altitude, HoverCommand, VehicleState
from schemas.io import AIR, Input, ServiceIO, service_io
from schemas.messages import AIRBORNE
from services.common.node import Node
from services.common.runner import EXIT_USAGE, Inputs, run_service, serve
from services.common.settings import ServiceSettings
from services.common.testing import FakeNode

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "services.md"

ROW = ServiceIO(
    "ceiling",
    "services.ceiling",
    (Input("state", 16), Input("altitude", 32, steps=True)),
    ("cmd/hover",),
    AIR,
    description="holds the drone once it climbs above a ceiling",
)

SERVICE = "ceiling"


@dataclass(frozen=True)
class CeilingSettings(ServiceSettings):
    """Settings of the ceiling service.

    Attributes
    ----------
    ceiling_m : float
        Highest altitude allowed, metres above take-off.
    """

    ceiling_m: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.ceiling_m > 0:
            raise ValueError(f"ceiling_m: must be > 0, got {self.ceiling_m}")


class CeilingService:
    """Sends one ``cmd/hover`` per flight when the altitude goes above the ceiling."""

    def __init__(self, node: Node, settings: CeilingSettings) -> None:
        self.settings = settings
        self.airborne = False
        self.held = False
        self._pub_hover = node.publisher("cmd/hover", HoverCommand)

    def on_state(self, state: VehicleState) -> None:
        if state.flying_state == "takingoff":
            self.held = False  # a new flight
        self.airborne = state.flying_state in AIRBORNE

    def on_altitude(self, alt: Altitude) -> None:
        if self.airborne and not self.held and alt.z_m > self.settings.ceiling_m:
            self.held = True
            reason = f"{alt.z_m:.1f} m is above the {self.settings.ceiling_m:.1f} m ceiling"
            self._pub_hover.put(HoverCommand(alt.stamp_ns, reason))


def run(node: Node, settings: CeilingSettings) -> None:
    serve(node, CeilingService(node, settings), service_io(SERVICE))


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(SERVICE, run, CeilingSettings, argv)


@pytest.fixture(autouse=True)
def _ceiling_in_the_table(monkeypatch: pytest.MonkeyPatch) -> None:
    """The example's row in the service table, as the walk-through's first step adds it."""
    monkeypatch.setattr(schemas.io, "SERVICES", (*schemas.io.SERVICES, ROW))
    monkeypatch.setitem(schemas.io._BY_NAME, ROW.name, ROW)


def state(stamp_ns: int, flying_state: str) -> VehicleState:
    return VehicleState(stamp_ns, flying_state, 80.0, "sim", True)


def test_the_ceiling_service_holds_once_above_its_ceiling():
    node = FakeNode(SERVICE)
    node.feed("state", state(1_000, "hovering"))
    node.feed("altitude", Altitude(2_000, 0, 9.5, "sim"))
    node.feed("altitude", Altitude(3_000, 1, 10.5, "sim"))
    node.feed("altitude", Altitude(4_000, 2, 11.0, "sim"))

    run(node, CeilingSettings(ceiling_m=10.0))

    assert node.announced  # its liveliness token was declared
    [hover] = node.published("cmd/hover")
    assert hover.stamp_ns == 3_000  # the stamp of the reading that decided it
    assert hover.reason == "10.5 m is above the 10.0 m ceiling"


def test_on_the_ground_nothing_is_sent_and_a_new_take_off_rearms_it():
    node = FakeNode(SERVICE)
    node.feed("altitude", Altitude(1_000, 0, 12.0, "sim"))  # no state yet: not airborne
    node.feed("state", state(2_000, "flying"))
    node.feed("altitude", Altitude(3_000, 1, 12.0, "sim"))
    node.feed("altitude", Altitude(4_000, 2, 12.5, "sim"))  # already held this flight
    node.feed("state", state(5_000, "landed"))
    node.feed("altitude", Altitude(6_000, 3, 12.0, "sim"))
    node.feed("state", state(7_000, "takingoff"))
    node.feed("state", state(8_000, "hovering"))
    node.feed("altitude", Altitude(9_000, 4, 10.2, "sim"))

    run(node, CeilingSettings())

    assert [h.stamp_ns for h in node.published("cmd/hover")] == [3_000, 9_000]


def test_the_runner_hands_the_state_over_before_the_altitude_it_steps_on():
    """Both pending in one round: the row lists ``state`` first, so it is handled first."""
    node = FakeNode(SERVICE)
    inputs = Inputs(node, CeilingService(node, CeilingSettings()), service_io(SERVICE))
    # Publishing on the node delivers to its own subscriptions, as Zenoh does.
    node.publisher("altitude").put_raw(b"not msgpack")  # counted and skipped
    node.publisher("altitude").put(Altitude(2_000, 0, 11.0, "sim"))
    node.publisher("state").put(state(1_000, "hovering"))

    assert inputs.handle_pending() == 2
    assert [h.stamp_ns for h in node.published("cmd/hover")] == [2_000]
    assert node.counters()["altitude"].undecodable == 1


def test_bad_settings_stop_the_service_before_any_session_is_opened(capsys):
    assert main(["--ceiling-m", "-1"]) == EXIT_USAGE
    assert "ceiling_m: must be > 0" in capsys.readouterr().err


def test_the_walk_through_shows_this_files_code():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.DOTALL)
    assert len(blocks) >= 3, "docs/services.md: the walk-through's python blocks are gone"
    source = Path(__file__).read_text(encoding="utf-8")
    missing = [b for b in blocks if b.strip() not in source]
    assert not missing, "docs/services.md shows code this test does not run:\n" + "\n".join(missing)
