"""``helipad up --backend mavlink --split`` lands ``helipad fake-autopilot`` in target mode.

The detector behind the ground router, the link in mutual TLS with a throw-away CA, the
camera served by the fake over RTSP and pulled by the bridge, as a user runs it; the
flight itself, and why each mode is flown once, are in test_mavlink_landing.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.conftest import Processes
from tests.integration.test_mavlink_landing import fly_the_fake_autopilot

pytestmark = pytest.mark.integration


@pytest.mark.timeout(180)
def test_helipad_up_split_with_the_mavlink_backend_lands_the_fake_autopilot_in_target_mode(
    tmp_path: Path, processes: Processes
) -> None:
    fly_the_fake_autopilot("target", True, tmp_path, processes, rtsp=True)
