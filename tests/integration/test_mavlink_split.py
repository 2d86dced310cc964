"""``helipad up --backend mavlink --split`` lands ``helipad fake-autopilot``, both modes.

The detector behind the ground router, the link in mutual TLS with a throw-away CA, as a
user runs it; the flight itself is test_mavlink_landing.py's.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.conftest import Processes
from tests.integration.test_mavlink_landing import fly_the_fake_autopilot

pytestmark = pytest.mark.integration


@pytest.mark.timeout(180)
@pytest.mark.parametrize("mode", ["velocity", "target"])
def test_helipad_up_split_with_the_mavlink_backend_lands_the_fake_autopilot(
    mode: str, tmp_path: Path, processes: Processes
) -> None:
    fly_the_fake_autopilot(mode, True, tmp_path, processes)
