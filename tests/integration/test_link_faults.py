"""Link faults between the air and ground routers (mutual TLS), through a faulty relay.

One split landing, the faults in the order a real flight would meet them: a 3 s stall
right after take-off (searching: the drone holds, nothing reaches the detector), then
200 ms delay with 100 ms jitter under a 2 Mbit/s cap until the pad is tracked (the
detection arrives late and the tracker catches up), then a reset of the connection
while tracking (the landing goes on on board; the air router reconnects). The landing
completes on the pad; the bridge rejects no command (none out of order) and flies only
what the on-board ibvs computed, since velocity commands never cross the link.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from services.common.procs import free_tcp_port
from services.launch import (
    AIR_SERVICES,
    Observer,
    RunOptions,
    client_node,
    split,
    truth_errors,
    wait_alive,
)
from tests.integration.linkrelay import LinkRelay

pytestmark = pytest.mark.integration


@pytest.mark.timeout(180)
def test_landing_completes_through_a_stall_delay_jitter_cap_and_reset(tmp_path: Path) -> None:
    link_port = free_tcp_port()
    opts = RunOptions(seed=6, stats_file=str(tmp_path / "stats.json"), link_port=link_port)
    phases: dict[str, float] = {}
    with LinkRelay(link_port, seed=6) as relay, split(
        opts, tmp_path / "logs", link_connect=f"tls/127.0.0.1:{relay.port}"
    ) as (stack, air, ground), client_node(ground, "groundspy", opts.vehicle) as spy:
        searched = spy.subscribe_raw("helipad/*/camera/search", depth=256, label="search")
        with client_node(air, "observer", opts.vehicle) as node:
            observer = Observer(node)
            wait_alive(node, (*AIR_SERVICES, "detector"), stack)
            observer.take_off(stack)
            t0 = time.monotonic()
            relay.faults.stall_until = t0 + 3.0
            phases["stall"] = t0
            state = {"tracking": 0}
            search_during_stall = [0]

            def faults(obs: Observer) -> None:
                now = time.monotonic()
                if "stalled" not in phases and now >= t0 + 0.5:  # what was in flight is in
                    search_during_stall[0] = -searched.counters.received
                    phases["stalled"] = now
                if "stall-end" not in phases and now >= relay.faults.stall_until - 0.3:
                    search_during_stall[0] += searched.counters.received  # before the flush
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

            landed = observer.until_landed(stack, 90, on_tick=faults)
            status = observer.wait_status(lambda s: s.flying_state == "landed", 2.0)
            pos_err, _ = truth_errors(observer.obs.truth)
            dropped = observer.obs.dropped()
        reconnect_deadline = time.monotonic() + 15
        while relay.connections < 2 and time.monotonic() < reconnect_deadline:
            time.sleep(0.1)
    assert set(phases) == {"stall", "stalled", "stall-end", "delay", "reset"}, phases
    assert search_during_stall[0] == 0, "search frames crossed a stalled link"
    assert landed and pos_err is not None and pos_err < 0.15, (landed, pos_err)
    assert status is not None and status.commands_rejected == 0
    assert relay.connections >= 2, "the air router did not reconnect after the reset"
    delayed_s = phases["reset"] - phases["delay"]
    print(f"touchdown error {pos_err} m; delay/jitter/cap phase {delayed_s:.1f} s "
          f"(to 15 tracked frames); frames dropped by the tracker {dropped}; bridge latency p50 "
          f"{status.latency_p50_ms} p95 {status.latency_p95_ms} p99 {status.latency_p99_ms} ms")
