import json

import cv2
import numpy as np
import pytest
import yaml

from helipad.camera import BEBOP2
from helipad.evaluate import run_trials, summarise
from helipad.geometry import CameraPose, PadPose
from helipad.pad import PAPER
from helipad.reference import Reference, reference_from_pose
from helipad.render import RenderConditions, render_view
from helipad.sim.closedloop import TrialResult
from services.cli import main


def result(landed, pos, yaw, t=10.0):
    return TrialResult("static", 0, "oracle", landed, t if landed else None, pos, yaw, [], {})


def test_summary_counts_success_within_10_cm_and_5_degrees():
    rs = [
        result(True, 0.02, 1.0),
        result(True, 0.12, 1.0),
        result(True, 0.05, 6.0),
        result(False, 3.0, 40.0),
    ]
    s = summarise(rs, "static")
    assert s["trials"] == 4 and s["landed"] == 3
    assert s["success_rate"] == pytest.approx(0.25)
    assert s["pos_err_m"]["max"] == pytest.approx(0.12)  # over landed trials only
    assert s["pos_err_m"]["p50"] == pytest.approx(0.05)
    assert s["yaw_err_deg"]["p95"] == pytest.approx(np.percentile([1.0, 1.0, 6.0], 95))
    assert set(s) >= {
        "scenario",
        "trials",
        "landed",
        "success_rate",
        "pos_err_m",
        "yaw_err_deg",
        "time_to_land_s",
    }


def test_summary_of_no_landing_has_empty_figures():
    s = summarise([result(False, 1.0, 1.0)], "wind")
    assert s["landed"] == 0 and s["success_rate"] == 0.0
    assert s["pos_err_m"] == {"p50": None, "p95": None, "max": None}


def test_trial_i_uses_seed_s_plus_i():
    seen = []
    run_trials("static", 2, seed=40, perception="oracle", progress=lambda i, r: seen.append(r.seed))
    assert seen == [40, 41]
    with pytest.raises(ValueError, match="perception"):
        run_trials("static", 1, perception="telepathy")


def test_eval_command_prints_the_json_figures_last_and_writes_a_plot(tmp_path, capsys):
    rc = main(
        [
            "eval",
            "--scenario",
            "static",
            "--trials",
            "1",
            "--seed",
            "41",
            "--oracle",
            "--json",
            "--plot",
            str(tmp_path),
        ]
    )
    assert rc == 0
    captured = capsys.readouterr()
    last = json.loads(captured.out.strip().splitlines()[-1])
    assert last["scenario"] == "static" and last["trials"] == 1
    assert last["perception"] == "oracle" and last["law"] == "ours"
    assert last["success_rate"] == 1.0
    assert "1/1" in captured.err  # the progress bar goes to stderr
    pngs = list(tmp_path.glob("*.png"))
    assert len(pngs) == 1 and cv2.imread(str(pngs[0])) is not None


def test_eval_command_runs_trials_in_worker_processes(capsys):
    assert main(["eval", "--trials", "2", "--seed", "42", "--oracle", "--jobs", "2", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    serial = summarise(run_trials("static", 2, seed=42, perception="oracle"), "static")
    assert last["trials"] == 2 and last["pos_err_m"] == serial["pos_err_m"]


def test_eval_command_rejects_bad_arguments(capsys):
    assert main(["eval", "--trials", "0", "--oracle"]) == 2
    assert main(["eval", "--pad", "nope", "--oracle"]) == 2
    assert main(["eval", "--pad-speed", "2", "--oracle"]) == 2
    assert "helipad eval" in capsys.readouterr().err


def test_teach_saves_the_features_of_an_image_as_the_reference(tmp_path, capsys):
    view = render_view(
        PAPER,
        BEBOP2,
        CameraPose(0.0, 0.0, 1.0, 0.1),
        PadPose(),
        np.random.default_rng(0),
        RenderConditions(noise_sigma=1.0),
    )
    image = tmp_path / "final.png"
    cv2.imwrite(str(image), view.image)
    out = tmp_path / "ref.yaml"
    assert main(["teach", str(image), "--pad", "paper", "-o", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    ref = Reference.from_dict(doc["reference"])
    assert ref.source == "taught" and ref.z_m == pytest.approx(1.0, rel=0.03)
    expected = reference_from_pose(PAPER, BEBOP2, 1.0, yaw_rad=0.1)
    assert np.abs(ref.xy - expected.xy).max() < 1.5 / BEBOP2.fx_px  # within ~1.5 px
    assert doc["pad"] == "paper" and len(doc["corners_uv"]) == 12


def test_teach_reports_unreadable_images_and_missing_pads(tmp_path, capsys):
    assert main(["teach", str(tmp_path / "none.png"), "-o", str(tmp_path / "r.yaml")]) == 2
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 856), 90, np.uint8))
    assert main(["teach", str(blank), "-o", str(tmp_path / "r.yaml")]) == 1
    assert "no pad" in capsys.readouterr().err
