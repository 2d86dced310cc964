"""``helipad detect``: one JSON line per image, errors per file, exit code 1."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose
from helipad.pad import PAPER
from helipad.render import render_view


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "detect", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )


def test_json_lines_errors_and_annotation(tmp_path):
    r = render_view(
        PAPER, BEBOP2, CameraPose(0, 0, 2.0, 0.0), PadPose(0, 0, 0.4), np.random.default_rng(0)
    )
    good = tmp_path / "pad.png"
    cv2.imwrite(str(good), r.image)
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.full((480, 856), 90, np.uint8))
    junk = tmp_path / "junk.jpg"
    junk.write_text("not an image")
    out_dir = tmp_path / "ann"
    res = run_cli(
        "--json",
        "--pad",
        "paper",
        "--annotate",
        str(out_dir),
        str(good),
        str(junk),
        str(tmp_path / "missing.png"),
        str(empty),
    )
    assert res.returncode == 1
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    expected = [str(good), str(junk), str(tmp_path / "missing.png"), str(empty)]
    assert [line["image"] for line in lines] == expected
    first = lines[0]
    assert first["found"] is True and len(first["corners_uv"]) == 12
    assert np.hypot(*(np.array(first["center_uv"]) - r.center_uv)) < 1.0
    assert set(first["checks"]) == {"diag_offset", "centroid_offset", "area_ratio"}
    assert first["ms"] > 0
    assert "error" in lines[1] and "error" in lines[2]
    assert lines[3]["found"] is False and lines[3]["corners_uv"] is None
    assert (out_dir / "pad_detect.png").exists() and (out_dir / "empty_detect.png").exists()


def test_unknown_pad_is_an_error():
    res = run_cli("--json", "--pad", "no-such-pad", "x.png")
    assert res.returncode != 0 and "error" in res.stdout
