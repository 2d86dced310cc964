"""``helipad bench mavlink``'s modes and summary on synthetic trials (no landing flown)."""

from __future__ import annotations

import argparse

import pytest

from services.bench.mavlink import MODES, _summary, register


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    return p


def test_both_is_still_the_two_mavlink_modes_and_all_adds_the_bebop_backend() -> None:
    assert MODES["both"] == ["velocity", "target"]
    assert MODES["all"] == ["velocity", "target", "bebop"]
    assert _parser().parse_args(["mavlink", "--mode", "bebop"]).mode == "bebop"
    assert _parser().parse_args(["mavlink"]).mode == "both"
    with pytest.raises(SystemExit):
        _parser().parse_args(["mavlink", "--mode", "ardupilot"])


def test_the_bebop_row_counts_success_as_the_mavlink_rows_do() -> None:
    def trial(seed: int, landed: bool, err: float, gaps: list[float]) -> dict[str, object]:
        return {
            "seed": seed,
            "landed": landed,
            "pos_err_m": err,
            "time_s": 10.0 + seed,
            "stream_intervals_s": gaps,
            "sent_intervals_s": [],
            "failsafes": [],
        }

    trials = [
        trial(0, True, 0.02, [0.05, 0.05]),
        trial(1, True, 0.15, [0.05, 0.07]),  # landed, but off the pad
        trial(2, False, 0.01, []),  # never touched down
    ]
    s = _summary("bebop", trials)
    assert (s["stream"], s["trials"], s["landed"], s["success"]) == ("PCMD", 3, 2, 1)
    assert s["success_rate"] == 0.333
    assert s["stream_interval_ms"]["n"] == 4 and s["stream_interval_ms"]["median"] == 50.0
    assert s["sent_interval_ms"] == {"n": 0, "median": None, "p95": None}
    assert [f["seed"] for f in s["failures"]] == [1, 2]
