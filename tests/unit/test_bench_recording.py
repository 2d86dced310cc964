"""The recording bench's summary and table, on synthetic runs (no stack is started)."""

from __future__ import annotations

import pytest

from services.bench.recording import (
    FIELDS,
    round_order,
    run_figures,
    run_line,
    summarise,
    table_lines,
)


def _run(p99: float, skipped: float = 0, **more: float | None) -> dict[str, float | None]:
    figures: dict[str, float | None] = dict.fromkeys(FIELDS)
    figures.update(p50_ms=p99 / 4, p95_ms=p99 / 2, p99_ms=p99, skipped=skipped)
    figures.update(more)
    return figures


def test_the_order_of_the_modes_is_rotated_every_round() -> None:
    orders = [round_order(i) for i in range(4)]
    assert orders == [
        ("none", "raw", "h264"),
        ("raw", "h264", "none"),
        ("h264", "none", "raw"),
        ("none", "raw", "h264"),
    ]
    assert round_order(1, ("none", "raw")) == ("raw", "none")


def test_run_figures_read_the_bridge_stats_and_leave_out_what_it_lacks() -> None:
    stats = {
        "latency_ms": {"p50": 10.0, "p95": 20.0, "p99": 30.5, "n": 400},
        "frames_skipped": 7,
    }
    got = run_figures(stats, dropped=3, mb_per_min=512.0, cpu_pct={"recorder": 25.0})
    assert (got["p50_ms"], got["p95_ms"], got["p99_ms"]) == (10.0, 20.0, 30.5)
    assert got["avail_p99_ms"] is None  # this bridge does not report it
    assert (got["skipped"], got["dropped"], got["commands"]) == (7.0, 3.0, 400.0)
    assert (got["mb_per_min"], got["recorder_cpu_pct"], got["router_cpu_pct"]) == (
        512.0,
        25.0,
        None,
    )

    stats["latency_available_ms"] = {"p50": 4.0, "p95": 8.0, "p99": 9.0, "n": 400}
    stats["latency_ms"] = {"p50": None, "p95": True, "p99": "12", "n": 0}  # not numbers
    got = run_figures(stats, dropped=0)
    assert (got["avail_p50_ms"], got["avail_p99_ms"]) == (4.0, 9.0)
    assert got["p50_ms"] is got["p95_ms"] is got["p99_ms"] is None
    assert run_figures({}, dropped=0)["skipped"] is None


def test_differences_are_taken_within_a_round_then_the_median_over_rounds() -> None:
    # The load drifts: round 2 is slow for every mode. The differences within each
    # round are +1, +2, +30 ms (median +2); the medians' difference would be 40 - 10.
    rounds = [
        {"none": _run(10.0, 5), "raw": _run(11.0, 5)},
        {"none": _run(100.0, 50), "raw": _run(102.0, 52)},
        {"none": _run(10.0, 5), "raw": _run(40.0, 9)},
    ]
    summary = summarise(rounds)
    assert summary["rounds"] == 3 and summary["modes"] == ["none", "raw"]
    assert summary["median"]["none"]["p99_ms"] == 10.0
    assert summary["median"]["raw"]["p99_ms"] == 40.0
    assert summary["diff"]["raw"]["p99_ms"] == 2.0
    assert summary["diff"]["raw"]["skipped"] == 2.0
    assert "none" not in summary["diff"]


def test_a_missing_mode_or_figure_is_left_out_of_its_medians() -> None:
    rounds = [
        {"none": _run(10.0), "raw": _run(12.0, mb_per_min=600.0), "h264": _run(11.0)},
        {"none": _run(20.0), "h264": _run(25.0, mb_per_min=20.0)},  # the raw run failed
    ]
    summary = summarise(rounds)
    assert summary["modes"] == ["none", "raw", "h264"]
    assert summary["diff"]["raw"]["p99_ms"] == 2.0  # one round only
    assert summary["diff"]["h264"]["p99_ms"] == 3.0  # median of +1 and +5
    assert summary["median"]["h264"]["mb_per_min"] == 20.0  # the run that had it
    assert summary["diff"]["h264"]["mb_per_min"] is None  # no size without recording
    assert summary["median"]["none"]["avail_p99_ms"] is None


def test_without_the_base_mode_there_are_no_differences() -> None:
    summary = summarise([{"raw": _run(12.0)}])
    assert summary["diff"] == {"raw": dict.fromkeys(FIELDS)}
    assert all(v is None for v in summary["diff"]["raw"].values())


def test_the_table_shows_medians_signed_differences_and_dashes_for_what_is_missing() -> None:
    rounds = [{"none": _run(10.0, 4), "raw": _run(12.0, 3, mb_per_min=600.0)}]
    lines = table_lines(summarise(rounds))
    assert lines[0] == "median over 1 round(s):"
    assert "available" not in lines[1]  # no run reported frame-available latency
    none_row, raw_row = lines[2], lines[3]
    assert none_row.split()[:2] == ["none", "2.5/5.0/10.0"]
    assert raw_row.split()[:5] == ["raw", "3.0/6.0/12.0", "3", "-", "600.0"]
    assert lines[4].startswith("difference against no recording")
    assert lines[5].split()[:5] == ["raw", "+0.5/+1.0/+2.0", "-1", "-", "-"]


def test_the_table_has_the_available_column_when_the_bridge_reports_it() -> None:
    avail = {"avail_p50_ms": 1.0, "avail_p95_ms": 2.0, "avail_p99_ms": 3.0}
    rounds = [{"none": _run(10.0, **avail), "h264": _run(14.0, **avail)}]
    lines = table_lines(summarise(rounds))
    assert "available->cmd" in lines[1]
    assert lines[2].split()[:3] == ["none", "2.5/5.0/10.0", "1.0/2.0/3.0"]
    assert lines[-1].split()[:3] == ["h264", "+1.0/+2.0/+4.0", "+0.0/+0.0/+0.0"]


@pytest.mark.parametrize("size", [None, 512.25])
def test_a_run_line_names_its_mode_and_figures(size: float | None) -> None:
    line = run_line("raw", _run(12.0, 2, mb_per_min=size, commands=300.0), "load 1.0")
    assert line.split()[:3] == ["raw", "capture->cmd", "3.0/6.0/12.0"]
    assert "skipped 2" in line and "300 commands" in line and line.endswith("; load 1.0")
    assert ("512.2 MB/min" in line) == (size is not None)
