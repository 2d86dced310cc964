"""``helipad up``'s supervisor on fake processes: restart at once, land on a crash loop."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import pytest

from services.launch import CrashLoop, Supervisor


def test_three_exits_within_the_window_are_a_loop_and_older_ones_are_forgotten():
    loop = CrashLoop(count=3, window_s=30.0)
    assert not loop.exited("tracker", 0.0)
    assert not loop.exited("tracker", 10.0)
    assert not loop.exited("ibvs", 11.0)  # per service
    assert not loop.exited("tracker", 31.0)  # the one at 0 s has left the window
    assert loop.exited("tracker", 35.0)  # 10, 31, 35


def test_bad_loop_parameters_are_refused():
    with pytest.raises(ValueError):
        CrashLoop(count=0)
    with pytest.raises(ValueError):
        CrashLoop(window_s=0.0)


@dataclass
class FakePopen:
    returncode: int | None = None

    def poll(self) -> int | None:
        return self.returncode


@dataclass
class FakeLaunched:
    name: str
    popen: FakePopen = field(default_factory=FakePopen)


class FakeStack:
    def __init__(self, names: list[str]) -> None:
        self.services = [FakeLaunched(n) for n in names]
        self.restarted: list[str] = []
        self.warm: set[str] = set()

    def keep_warm(self, name: str) -> Any:
        self.warm.add(name)
        return FakeLaunched(name)

    def exited(self) -> list[Any]:
        return [p for p in self.services if p.popen.poll() is not None]

    def restart(self, old: Any) -> tuple[Any, bool]:
        new = FakeLaunched(old.name)
        self.services[self.services.index(old)] = new
        self.restarted.append(old.name)
        return new, old.name in self.warm

    def forget(self, old: Any) -> None:
        self.services.remove(old)

    def find(self, name: str) -> Any:
        return next(p for p in self.services if p.name == name)


class FakeObserver:
    def __init__(self) -> None:
        self.sent: list[Any] = []
        log = SimpleNamespace(warning=lambda *a: None, error=lambda *a: None)
        pub = SimpleNamespace(put=self.sent.append)
        self.node = SimpleNamespace(log=log, publisher=lambda key, cls: pub)


def _crash(stack: FakeStack, name: str, code: int = -9) -> None:
    stack.find(name).popen.returncode = code


def test_a_crashed_tracker_is_restarted_and_the_bridge_is_left_alone():
    stack, obs, now = FakeStack(["bebop_bridge", "tracker", "ibvs"]), FakeObserver(), [0.0]
    sup = Supervisor(stack, clock=lambda: now[0])  # type: ignore[arg-type]
    _crash(stack, "tracker")
    sup.tick(obs)  # type: ignore[arg-type]
    assert stack.restarted == ["tracker"] and stack.exited() == []
    assert [(r.service, r.exit_code, r.warm) for r in sup.restarts] == [("tracker", -9, True)]
    _crash(stack, "bebop_bridge", 1)
    sup.tick(obs)  # type: ignore[arg-type]
    assert stack.restarted == ["tracker"]  # not the bridge: until_landed reports it
    assert [p.name for p in stack.exited()] == ["bebop_bridge"]
    assert obs.sent == [] and sup.crash_loop is None


def test_the_third_crash_in_30_s_lands_in_place_with_the_reason():
    stack, obs, now = FakeStack(["bebop_bridge", "detector"]), FakeObserver(), [0.0]
    sup = Supervisor(stack, clock=lambda: now[0])  # type: ignore[arg-type]
    for t in (1.0, 5.0, 9.0):
        now[0] = t
        _crash(stack, "detector", 1)
        sup.tick(obs)  # type: ignore[arg-type]
    assert stack.restarted == ["detector", "detector"]
    assert sup.crash_loop is not None and "detector exited 3 times within 30 s" in sup.crash_loop
    assert len(obs.sent) == 1 and type(obs.sent[0]).__name__ == "LandCommand"
    assert obs.sent[0].reason == sup.crash_loop
    assert [p.name for p in stack.services] == ["bebop_bridge"]  # forgotten, not restarted


def test_standbys_are_kept_for_the_restartable_services_that_run_only():
    stack = FakeStack(["bebop_bridge", "tracker", "ibvs"])
    Supervisor(stack)  # type: ignore[arg-type]
    assert stack.warm == {"tracker", "ibvs"}  # no detector in this stack, never the bridge
    cold = FakeStack(["bebop_bridge", "tracker"])
    sup = Supervisor(cold, warm=False)  # type: ignore[arg-type]
    assert cold.warm == set()
    _crash(cold, "tracker")
    sup.tick(FakeObserver())  # type: ignore[arg-type]
    assert [(r.service, r.warm) for r in sup.restarts] == [("tracker", False)]
