"""Process faults under ``helipad up``'s supervisor: restarts, and a crash loop.

Real processes on one router: the tracker and then the ibvs are SIGKILLed mid-landing
and restarted, each by releasing its warm standby (then a new standby is started for
the next crash); the drone holds meanwhile if the outage outlasts a hold's threshold
(the ibvs holds on old features, the bridge hovers without commands), and the landing
completes on the pad. A detector that keeps dying (three exits within 30 s) lands the drone in
place, and the supervisor says why.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from services.launch import (
    SERVICES,
    Observer,
    RunOptions,
    Supervisor,
    client_node,
    one_machine,
    truth_errors,
    wait_alive,
)

pytestmark = pytest.mark.integration


@pytest.mark.timeout(150)
def test_a_killed_tracker_and_ibvs_are_restarted_and_the_landing_completes(tmp_path: Path):
    opts = RunOptions(seed=4, stats_file=str(tmp_path / "stats.json"))
    with (
        one_machine(opts, tmp_path / "logs") as (stack, endpoint),
        client_node(endpoint, "observer", opts.vehicle) as node,
    ):
        observer = Observer(node)
        wait_alive(node, SERVICES, stack)
        supervisor = Supervisor(stack)
        watches = {name: node.watch_alive(name) for name in ("tracker", "ibvs")}
        plan = ["tracker", "ibvs"]
        state = {"tracking": 0, "killed": None, "killed_at": 0.0, "gone": False}
        back_s: dict[str, float] = {}
        hover_seen: dict[str, bool] = {}
        observer.take_off(stack)

        def fault(obs: Observer) -> None:
            inject(obs)
            supervisor.tick(obs)  # after the kill, as a real crash is seen: by the next check

        def inject(obs: Observer) -> None:
            killed = state["killed"]
            if killed is not None:
                status = obs.last_status
                if status is not None and status.safety_state.startswith("hover"):
                    hover_seen[killed] = True
                if not watches[killed].alive:
                    state["gone"] = True  # its token is gone: the next one is the new process
                elif state["gone"]:
                    back_s[killed] = time.monotonic() - state["killed_at"]
                    state.update(killed=None, tracking=0, gone=False)
                return
            if obs.last_track is not None and obs.last_track.status == "tracking":
                state["tracking"] += 1
            if plan and state["tracking"] >= 10:
                name = plan.pop(0)
                stack.find(name).popen.send_signal(signal.SIGKILL)
                stack.find(name).popen.wait(5)
                state.update(killed=name, killed_at=time.monotonic())

        landed = observer.until_landed(stack, 90, on_tick=fault)
        pos_err, _ = truth_errors(observer.obs.truth)
        standbys = list(stack.standbys.values())  # the new ones, for the next crash
    assert [r.service for r in supervisor.restarts] == ["tracker", "ibvs"]
    assert all(r.exit_code == -signal.SIGKILL for r in supervisor.restarts)
    assert all(r.warm for r in supervisor.restarts), "a restart was not from a standby"
    assert sorted(p.name for p in standbys) == ["detector", "ibvs", "tracker"]
    assert all(p.popen.poll() is not None for p in standbys), "a standby outlived the stack"
    assert set(back_s) == {"tracker", "ibvs"}, back_s
    # A standby is back in well under the bridge's 300 ms watchdog or the ibvs's feature age,
    # so the drone need not have hovered: what it flew meanwhile was never stale (the
    # ibvs holds when its features age, the bridge when commands stop); hovers are printed.
    assert supervisor.crash_loop is None
    assert landed and pos_err is not None and pos_err < 0.15, (landed, pos_err)
    print(
        f"back online after SIGKILL (s): {back_s}; hover seen {hover_seen}; "
        f"touchdown error {pos_err} m"
    )


@pytest.mark.timeout(120)
def test_a_crash_loop_lands_the_drone_in_place_and_says_why(tmp_path: Path):
    opts = RunOptions(seed=5, stats_file=str(tmp_path / "stats.json"))
    with (
        one_machine(opts, tmp_path / "logs") as (stack, endpoint),
        client_node(endpoint, "observer", opts.vehicle) as node,
    ):
        observer = Observer(node)
        wait_alive(node, SERVICES, stack)
        supervisor = Supervisor(stack)
        observer.take_off(stack)
        kills = [0]

        def keep_killing_the_detector(obs: Observer) -> None:
            if supervisor.crash_loop is None and kills[0] < 3:
                detector = stack.find("detector").popen
                if detector.poll() is None:
                    detector.send_signal(signal.SIGKILL)
                    detector.wait(5)
                    kills[0] += 1
            supervisor.tick(obs)

        touched_down = observer.until_landed(stack, 60, on_tick=keep_killing_the_detector)
        tracked = observer.last_track is not None and observer.last_track.status == "tracking"
    assert kills[0] == 3
    assert [r.service for r in supervisor.restarts] == ["detector", "detector"]
    assert supervisor.crash_loop is not None and "detector exited 3 times" in supervisor.crash_loop
    assert touched_down, "the drone was not put down after the crash loop"
    assert not tracked  # never found the pad: it landed where it was
