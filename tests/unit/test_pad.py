"""Pad profiles, acceptance ranges, pad files and ``helipad pad``."""

import json
import math

import numpy as np
import pytest

from helipad.pad import (
    AREA_RATIO_MARGIN,
    MAT,
    PAPER,
    PROFILES,
    PadSpec,
    acceptance_from_geometry,
    get_profile,
)
from services.cli import main
from services.padfile import PadFileError, load_pad, save_pad


def test_paper_pad_passes_the_papers_own_area_check():
    # H area by hand: 2 bars 0.09 x 0.36 and a crossbar 0.09 x 0.09
    assert PAPER.h_area_m2 == pytest.approx(2 * 0.09 * 0.36 + 0.09 * 0.09)
    assert PAPER.area_ratio == pytest.approx(0.0729 / (math.pi * 0.30**2))
    assert 0.2 <= PAPER.area_ratio <= 0.4
    assert (PAPER.area_ratio_min, PAPER.area_ratio_max, PAPER.center_tolerance) == (
        0.2,
        0.4,
        0.0825,
    )


def test_mat_is_a_thin_stroke_pad_with_about_8_percent_h():
    assert 0.08 <= MAT.area_ratio <= 0.09  # the dataset README: "about 8 %"
    assert MAT.area_ratio_min < MAT.area_ratio < MAT.area_ratio_max
    assert MAT.area_ratio_max < 0.2  # the paper's range would reject it
    assert MAT.h_stroke_m / MAT.ring_inner_radius_m == pytest.approx(0.109, abs=0.003)
    assert MAT.ring_outer_radius_m / MAT.ring_inner_radius_m == pytest.approx(1.111, abs=0.003)
    assert MAT.ground_size_m >= 2 * MAT.ring_outer_radius_m


def test_acceptance_from_geometry_brackets_the_nominal_ratio():
    acc = acceptance_from_geometry(0.3, 0.36, 0.27, 0.09, 0.09, margin=0.25)
    nominal = PAPER.area_ratio
    assert acc.area_ratio_min == pytest.approx(0.75 * nominal, abs=1e-4)
    assert acc.area_ratio_max == pytest.approx(1.25 * nominal, abs=1e-4)
    assert acc.center_tolerance == 0.0825
    # the mat's ranges are exactly what its geometry implies
    mat = acceptance_from_geometry(
        MAT.ring_inner_radius_m, MAT.h_height_m, MAT.h_width_m, MAT.h_stroke_m, MAT.h_crossbar_m
    )
    assert mat.area_ratio_min == MAT.area_ratio_min and mat.area_ratio_max == MAT.area_ratio_max
    assert mat.area_ratio_min == pytest.approx(MAT.area_ratio * (1 - AREA_RATIO_MARGIN), abs=1e-4)


def test_acceptance_is_scale_free():
    a = acceptance_from_geometry(0.3, 0.36, 0.27, 0.09, 0.09)
    b = acceptance_from_geometry(30.0, 36.0, 27.0, 9.0, 9.0)
    assert a == b


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"margin": 0.0}, "margin"),
        ({"margin": 1.0}, "margin"),
        ({"center_tolerance": 0.0}, "center_tolerance"),
    ],
)
def test_acceptance_rejects_bad_options(kwargs, name):
    with pytest.raises(ValueError, match=name):
        acceptance_from_geometry(0.3, 0.36, 0.27, 0.09, 0.09, **kwargs)


def test_acceptance_rejects_non_positive_geometry():
    with pytest.raises(ValueError, match="h_stroke_m"):
        acceptance_from_geometry(0.3, 0.36, 0.27, -0.09, 0.09)
    with pytest.raises(ValueError, match="ring_inner_radius_m"):
        acceptance_from_geometry(float("nan"), 0.36, 0.27, 0.09, 0.09)


@pytest.mark.parametrize("pad", list(PROFILES.values()), ids=list(PROFILES))
def test_profile_corners_are_the_h_vertices_in_label_order(pad):
    corners = pad.corners_m()
    assert corners.shape == (12, 2)
    vertices = {tuple(np.round(v, 9)) for v in pad.h_vertices_m()}
    assert {tuple(np.round(c, 9)) for c in corners} == vertices
    # section 3: the first four are the outermost quadrilateral (largest area)
    outer = corners[:4]
    assert set(map(tuple, np.abs(outer).round(9))) == {(pad.h_width_m / 2, pad.h_height_m / 2)}


def test_get_profile_names_the_choices():
    assert get_profile("mat") is MAT
    with pytest.raises(ValueError, match="mat, orange, paper, print"):
        get_profile("nope")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"ring_inner_radius_m": 0.5}, "inner < outer"),
        ({"h_stroke_m": 0.2}, "h_stroke_m"),
        ({"h_crossbar_m": 0.5}, "h_crossbar_m"),
        ({"h_height_m": 0.6}, "fit inside the ring"),
        ({"ground_size_m": 0.5}, "ground_size_m"),
        ({"area_ratio_min": 0.5}, "area ratio"),
        ({"center_tolerance": 0.0}, "center_tolerance"),
        ({"h_gray": 300}, "h_gray"),
        ({"ground_gray": 1.5}, "ground_gray"),
        ({"ring_gray": 20}, "brighter"),
        ({"h_width_m": "wide"}, "h_width_m"),
        ({"ring_outer_radius_m": float("inf")}, "ring_outer_radius_m"),
        ({"name": ""}, "name"),
    ],
)
def test_padspec_rejects_impossible_pads_by_name(changes, message):
    data = PAPER.to_dict() | changes
    with pytest.raises(ValueError, match=message):
        PadSpec.from_dict(data)


def test_from_dict_names_unknown_and_missing_fields():
    with pytest.raises(ValueError, match=r"unknown pad profile field.*colour"):
        PadSpec.from_dict(PAPER.to_dict() | {"colour": "red"})
    data = PAPER.to_dict()
    del data["h_stroke_m"]
    with pytest.raises(ValueError, match=r"missing pad profile field.*h_stroke_m"):
        PadSpec.from_dict(data)


def test_pad_file_round_trips(tmp_path):
    path = tmp_path / "mine.yaml"
    save_pad(MAT, path)
    assert load_pad(str(path)) == MAT
    assert "area_ratio" in path.read_text().splitlines()[1]  # the header documents the ratio


def test_load_pad_takes_builtin_names():
    assert load_pad("paper") is PAPER and load_pad("mat") is MAT


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("name: [unclosed", "bad YAML"),
        ("", "empty"),
        ("- 1\n- 2\n", "mapping"),
        ("name: x\nring_outer_radius_m: 0.3\n", "missing pad profile field"),
        ("colour: red\n", "unknown pad profile field"),
    ],
)
def test_load_pad_explains_bad_files(tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    with pytest.raises(PadFileError, match=message) as info:
        load_pad(str(path))
    assert "bad.yaml" in str(info.value)


def test_load_pad_explains_missing_files_and_unknown_names(tmp_path):
    with pytest.raises(PadFileError, match="not found"):
        load_pad(str(tmp_path / "gone.yaml"))
    with pytest.raises(PadFileError, match="not a built-in profile"):
        load_pad("helipad-9000")
    with pytest.raises(PadFileError):
        load_pad("")


def test_save_pad_rejects_non_pads_and_unwritable_paths(tmp_path):
    with pytest.raises(ValueError, match="pad"):
        save_pad({"name": "x"}, tmp_path / "x.yaml")  # type: ignore[arg-type]
    with pytest.raises(PadFileError, match="cannot write"):
        save_pad(PAPER, tmp_path / "no" / "such" / "dir.yaml")


def test_cli_pad_show_prints_profile_json(capsys):
    assert main(["pad", "show", "mat", "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["name"] == "mat" and len(info["corners_m"]) == 12
    assert info["area_ratio"] == pytest.approx(MAT.area_ratio, abs=1e-4)


def test_cli_pad_show_fails_cleanly_on_unknown_pad(capsys):
    assert main(["pad", "show", "nope"]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and "nope" in captured.err
