"""The split deployment: air and ground routers joined over loopback, real processes.

The link's rules are the routers' own (config/air-router.json5); these tests check what
crosses it, and what happens when the ground side disappears.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
import zenoh

from schemas.keys import KEYS
from services.launch import (
    AIR_ROUTER_CONFIG,
    AIR_SERVICES,
    Observer,
    RunOptions,
    client_node,
    restart_router,
    split,
    wait_alive,
)

ONBOARD_ONLY = sorted(f"helipad/*/{k.name}" for k in KEYS if not k.crosses_link)


def test_air_router_allows_the_ground_station_no_onboard_only_key_of_the_key_table() -> None:
    # Default deny: the on-board-only keys are in no rule of the ground station's policy
    # (tests/unit/test_link_acl.py checks every key of every role).
    config = zenoh.Config.from_file(str(AIR_ROUTER_CONFIG))
    acl = json.loads(config.get_json("access_control"))
    assert acl["default_permission"] == "deny"
    (policy,) = [p for p in acl["policies"] if p["subjects"] == ["ground-station"]]
    listed = {k for r in acl["rules"] if r["id"] in policy["rules"] for k in r["key_exprs"]}
    assert listed and not listed & set(ONBOARD_ONLY)


class _HoldingWithoutTheGroundError(Exception):
    """The track was lost after the ground went: the drone holds, searching."""


#: A track lost this long after the ground went is a hold (no detector to find it again).
HELD_AFTER_S = 2.0


@pytest.mark.timeout(200)
def test_split_landing_completes_when_the_ground_is_lost_while_tracking(tmp_path: Path) -> None:
    # The landing goes on with the tracker alone. Should the track be lost on the way
    # (a loaded machine loses it now and then near the ground), there is no detector to
    # find it again: the drone must hold, and land once the ground is back.
    opts = RunOptions(seed=1, stats_file=str(tmp_path / "stats.json"))
    with (
        split(opts, tmp_path / "logs") as (stack, air, ground),
        client_node(air, "observer", opts.vehicle) as node,
        client_node(ground, "groundspy", opts.vehicle) as spy,
    ):
        onboard = [spy.subscribe_raw(k, depth=64, label=k) for k in ONBOARD_ONLY]
        search = spy.subscribe_raw("helipad/*/camera/search", depth=64, label="search")
        detection = spy.subscribe_raw("helipad/*/detection", depth=64, label="detection")
        observer = Observer(node)
        wait_alive(node, AIR_SERVICES, stack)
        wait_alive(spy, ("detector",), stack)
        observer.take_off(stack)
        tracked: dict[str, float | bool] = {"frames": 0, "killed": False, "lost_at": 0.0}

        def kill_ground_once_tracking(obs: Observer) -> None:
            tracking = obs.last_track is not None and obs.last_track.status == "tracking"
            if tracking:
                tracked["frames"] = float(tracked["frames"]) + 1
            if tracked["frames"] >= 10 and not tracked["killed"]:
                stack.find("ground-router").popen.send_signal(signal.SIGKILL)
                stack.find("ground-router").popen.wait(5)
                tracked["killed"] = True
            elif tracked["killed"] and not tracking:
                lost_at = float(tracked["lost_at"]) or time.monotonic()
                tracked["lost_at"] = lost_at
                if time.monotonic() - lost_at > HELD_AFTER_S:
                    raise _HoldingWithoutTheGroundError
            else:
                tracked["lost_at"] = 0.0

        # The detector is a client of the dead router: it keeps running, reconnecting.
        held = False
        try:
            landed = observer.until_landed(stack, 60, on_tick=kill_ground_once_tracking)
        except _HoldingWithoutTheGroundError:
            held, landed = True, False
            obs = observer.poll()
            assert not obs.landed and obs.truth is not None and obs.truth.drone_z_m > 0.3, obs
            restart_router(stack, "ground-router")
            landed = observer.until_landed(stack, 60)
        print(json.dumps({"held_until_the_ground_came_back": held, "landed": landed}))
        raw_seen = {sub.name: sub.counters.received for sub in onboard}
        search_seen, detections_seen = search.counters.received, detection.counters.received
    assert tracked["killed"], "never tracked 10 frames before the deadline"
    assert landed, "the landing did not complete on board after the ground was lost" + (
        " (held, and not after the ground came back)" if held else ""
    )
    assert search_seen > 0 and detections_seen > 0, "nothing crossed the link"
    assert raw_seen == dict.fromkeys(ONBOARD_ONLY, 0), f"on board only, seen: {raw_seen}"


@pytest.mark.timeout(150)
def test_split_drone_holds_without_the_ground_and_lands_when_it_returns(tmp_path: Path) -> None:
    opts = RunOptions(seed=2, stats_file=str(tmp_path / "stats.json"))
    with (
        split(opts, tmp_path / "logs") as (stack, air, ground),
        client_node(air, "observer", opts.vehicle) as node,
    ):
        observer = Observer(node)
        with client_node(ground, "groundspy", opts.vehicle) as spy:
            wait_alive(spy, ("detector",), stack)
        wait_alive(node, AIR_SERVICES, stack)
        stack.find("ground-router").popen.send_signal(signal.SIGKILL)
        stack.find("ground-router").popen.wait(5)
        observer.take_off(stack)
        # Searching with no detector: the drone must stay up and never land.
        hold_until = time.monotonic() + 6.0
        while time.monotonic() < hold_until:
            node.wait(0.1)
            obs = observer.poll()
            assert not obs.landed
        assert observer.last_track is not None and observer.last_track.status != "tracking"
        assert obs.truth is not None and obs.truth.drone_z_m > 1.0
        restart_router(stack, "ground-router")
        landed = observer.until_landed(stack, 60)
    assert landed, "no landing after the ground router came back"
