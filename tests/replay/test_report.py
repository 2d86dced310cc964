"""``helipad report``: plots and index.html from good, partial and foreign files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import schemas
from helipad.camera import BEBOP2
from schemas import keys
from services.cli import main as cli
from services.mcaptools.report import TOUCHDOWN_Z_M, make_report
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter, WriterParams

#: The run of tests/data/json-views-v1.mcap (214x120 frames, seed 5).
OLD_RUN = SyntheticRun(duration_s=1.5, tau_s=0.4, search_s=0.2)

PLOTS = (
    "error_norm.png",
    "velocity.png",
    "altitude.png",
    "states.png",
    "latency.png",
    "trajectory.png",
    "camera_view.png",
)

#: A recording made with the writer of JSON views (before the views went protobuf).
OLD_FORMAT = Path(__file__).parent.parent / "data" / "json-views-v1.mcap"


def _record(path: Path, items: list[tuple[str, bytes, int]], view: bool = True) -> Path:
    # an unpaced test run: a queue as deep as the run, so no camera view is dropped
    params = WriterParams(chunk_duration_s=0.5, view=view, view_queue_size=len(items))
    with RunWriter(path, params) as writer:
        for key, payload, log_ns in items:
            writer.write(key, payload, log_ns)
    return path


@pytest.fixture(scope="module")
def landing(tmp_path_factory: pytest.TempPathFactory):
    items = list(synthetic_run(SyntheticRun(duration_s=2.5, tau_s=0.5), seed=11))
    return _record(tmp_path_factory.mktemp("rep") / "landing.mcap", items), items


def test_a_sim_run_gets_every_plot_and_an_index_that_shows_them(landing, tmp_path):
    path, _ = landing
    report = make_report(path, tmp_path / "out")
    assert report.missing == []
    assert [Path(f).name for f in report.figures] == list(PLOTS)
    page = Path(report.index_html).read_text()
    for name in PLOTS:
        image = cv2.imread(str(tmp_path / "out" / name))
        assert image is not None and image.shape[0] > 300 and image.shape[1] > 800, name
        assert f"src='{name}'" in page
    assert "not complete" not in page


def test_touchdown_error_and_latency_are_those_of_the_recorded_messages(landing, tmp_path):
    path, items = landing
    summary = make_report(path, tmp_path / "out").summary
    truth = [schemas.decode(p, schemas.SimTruth) for k, p, _ in items if k.endswith("/sim/truth")]
    top = max(range(len(truth)), key=lambda i: truth[i].drone_z_m)
    touch = next(t for t in truth[top:] if t.drone_z_m <= TOUCHDOWN_Z_M)
    expected = math.hypot(touch.drone_x_m - touch.pad_x_m, touch.drone_y_m - touch.pad_y_m)
    assert summary["touchdown_error_m"] == pytest.approx(expected)
    frame_log = {
        schemas.decode(p, schemas.CameraImage).stamp_ns: t
        for k, p, t in items
        if k.endswith("/camera/image")
    }
    lat = sorted(
        (t - frame_log[schemas.decode(p, schemas.VelocityCommand).stamp_ns]) / 1e6
        for k, p, t in items
        if k.endswith("/cmd/velocity")
    )
    assert summary["latency_ms_median"] == pytest.approx(lat[len(lat) // 2], abs=0.6)
    counts = summary["counts"]
    assert counts["ibvs/status"] == sum(k.endswith("/ibvs/status") for k, _, _ in items)


def test_a_run_without_controller_or_truth_says_what_is_missing(tmp_path):
    items = [
        it
        for it in synthetic_run(SyntheticRun(duration_s=0.5), seed=1)
        if it[0] in (keys.key_expr("camera/image"), keys.key_expr("track"))
    ]
    path = _record(tmp_path / "frames.mcap", items, view=False)
    report = make_report(path, tmp_path / "out")
    assert [Path(f).name for f in report.figures] == ["states.png"]
    text = " ".join(report.missing)
    for what in ("ibvs/status", "cmd/velocity", "altitude", "sim/truth", "no camera view"):
        assert what in text
    page = Path(report.index_html).read_text()
    assert "Missing" in page and "sim/truth" in page


def test_a_truncated_file_reports_what_it_could_read_and_says_so(landing, tmp_path):
    path, _ = landing
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    report = make_report(cut, tmp_path / "out")
    assert not report.summary["complete"] and "cut off" in report.summary["problem"]
    assert 0 < report.summary["counts"]["camera/image"] < 75
    page = Path(report.index_html).read_text()
    assert "not complete" in page and "helipad mcap recover" in page


def test_cli_report_on_good_and_foreign_files(landing, tmp_path, capsys):
    path, _ = landing
    assert cli(["report", str(path), "-o", str(tmp_path / "r"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(data["figures"]) == len(PLOTS)
    text = tmp_path / "notes.mcap"
    text.write_text("just text")
    assert cli(["report", str(text), "-o", str(tmp_path / "r2")]) == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err
    assert not (tmp_path / "r2").exists()


def _drawn(report: Any) -> Any:
    image = cv2.imread(str(Path(report.index_html).parent / "camera_view.png"))
    assert image is not None
    return image


def test_the_camera_view_is_the_last_tracked_frame_with_its_overlays(landing, tmp_path):
    path, _ = landing
    report = make_report(path, tmp_path / "out")
    assert report.summary["view_formats"] == {"protobuf": 11}
    assert report.summary["camera_view_overlays"] == "track"
    image = _drawn(report)
    assert image.shape == (480, 856, 3)
    # the track box is drawn in its colour (blue-ish BGR), which a grey frame has nowhere
    blue = (image[:, :, 0] > 200) & (image[:, :, 2] < 120)
    assert blue.sum() > 200


def test_an_old_recording_with_json_views_gets_the_same_report(tmp_path):
    report = make_report(OLD_FORMAT, tmp_path / "old")
    assert report.summary["view_formats"] == {"json": 7}
    assert report.summary["complete"] and report.missing == []
    assert [Path(f).name for f in report.figures] == list(PLOTS)
    # the same run recorded with protobuf views draws the very same camera view
    items = list(synthetic_run(OLD_RUN, seed=5, camera=BEBOP2.scaled(214, 120)))
    new = make_report(_record(tmp_path / "new.mcap", items), tmp_path / "new")
    assert new.summary["view_formats"] == {"protobuf": 11}
    assert np.array_equal(_drawn(report), _drawn(new))
