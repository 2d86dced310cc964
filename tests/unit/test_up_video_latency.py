"""``helipad up --video-latency-ms`` and ``--scenario``: from the flag to the sim backend,
and what the summary's latency is measured from."""

from __future__ import annotations

import pytest

from services.bebop_bridge.service import FRAME_STAMPS, BridgeSettings, make_backend
from services.cli import main
from services.launch import RunOptions, service_specs


def test_the_flag_reaches_the_bridge_and_the_sim_backend_delays_its_video_by_it():
    specs = {s.name: s.args for s in service_specs(RunOptions(video_latency_ms=180.0))}
    bridge = specs["bebop_bridge"]
    assert bridge[bridge.index("--video-latency-ms") + 1] == "180"
    assert all("--video-latency-ms" not in s.args for s in service_specs(RunOptions()))
    backend = make_backend(BridgeSettings(scenario="bebop", seed=3, video_latency_ms=180.0))
    assert backend.setup.video.latency_s == pytest.approx(0.180)  # type: ignore[attr-defined]
    assert backend.setup.video.jitter_s > 0  # type: ignore[attr-defined]  # the scenario's
    own = make_backend(BridgeSettings(scenario="bebop", seed=3))
    assert 0.120 <= own.setup.video.latency_s <= 0.250  # type: ignore[attr-defined]
    assert own.setup.command_link.latency_s > 0  # type: ignore[attr-defined]
    assert make_backend(BridgeSettings()).setup.video.ideal  # type: ignore[attr-defined]


def test_a_bad_latency_is_refused_by_name():
    with pytest.raises(ValueError, match="video_latency_ms"):
        BridgeSettings(video_latency_ms=-1.0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["up", "--video-latency-ms", "2500"], "--video-latency-ms must be in [0, 2000]"),
        (["up", "--backend", "bebop", "--video-latency-ms", "100"], "goes with --backend sim"),
    ],
)
def test_broken_latency_flags_are_one_line_and_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_the_summary_line_names_what_the_latency_is_measured_from(capsys):
    from services.cli.commands.up import _print

    summary = {
        "landed": True,
        "time_s": 14.0,
        "pos_err_m": 0.02,
        "yaw_err_deg": 0.3,
        "frames": 420,
        "dropped": 0,
        "latency_ms": {"p50": 210.0, "p95": 260.0, "p99": 280.0},
    }
    for backend in ("sim", "bebop"):
        _print({**summary, "latency_from": FRAME_STAMPS[backend]}, as_json=False)
    out = capsys.readouterr().out
    assert "latency frame capture->command p50 210.0" in out
    assert "latency frame arrival->command p50 210.0" in out
