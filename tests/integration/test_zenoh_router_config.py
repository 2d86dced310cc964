"""The example router config does what its comments say (pointed at loopback)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from schemas.keys import KEYS, spec_for
from services.common.runner import ZenohNode
from services.common.zenoh_config import build_config
from tests.integration.conftest import REPO, sample_messages, start_router

pytestmark = pytest.mark.integration

EXAMPLE = REPO / "config" / "router.json5"


def test_example_config_denies_onboard_keys_and_downsamples_search_frames_on_the_link(
    processes, tmp_path: Path
):
    # The example guards the Wi-Fi interface; here the "link" is loopback.
    config_file = tmp_path / "router-lo.json5"
    config_file.write_text(EXAMPLE.read_text().replace('"wlan0"', '"lo"'))
    router = start_router(processes, ["--config", str(config_file)])
    config = build_config(
        mode="client", connect=[router.endpoint], multicast_scouting=False, env={}
    )
    names = ["camera/image", "cmd/velocity", "cmd/land", "camera/search"]
    samples = sample_messages()
    with (
        ZenohNode.open("air", "acl", config) as air,
        ZenohNode.open("ground", "acl", config) as ground,
    ):
        subs: dict[str, Any] = {name: ground.subscribe(name, depth=64) for name in names}
        time.sleep(0.3)  # let the subscriptions reach the router
        t0 = time.monotonic()
        for _ in range(20):
            for name in names:
                air.publisher(name).put(samples[spec_for(name).msg_type])
            time.sleep(0.05)
        elapsed_s = time.monotonic() - t0
        time.sleep(0.3)
        got = {name: subs[name].counters.received for name in names}

    onboard_only = {s.name for s in KEYS if not s.crosses_link}
    assert {"camera/image", "cmd/velocity"} <= onboard_only  # the table agrees with the config
    assert got["camera/image"] == 0
    assert got["cmd/velocity"] == 0
    assert got["cmd/land"] == 20  # allowed and not downsampled
    assert 1 <= got["camera/search"] <= 5.0 * elapsed_s + 2, got  # capped at 5 Hz
