"""The Foxglove layout kept in config/: generated, and every topic and path in a recording."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from schemas import keys
from services.mcaptools import views
from services.mcaptools.layout import (
    LAYOUT_PATH,
    LAYOUT_PATHS,
    check_layout,
    layout_json,
    main,
    references,
)
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter

pytest.importorskip("foxglove", reason="the viz extra (foxglove-sdk) is part of make test")

OLD_FORMAT = Path(__file__).parent.parent / "data" / "json-views-v1.mcap"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A landing with a search, a detection, tracking, touchdown and every viewed key."""
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    with RunWriter(path) as writer:
        for key, payload, log_ns in synthetic_run(SyntheticRun(duration_s=2.0, tau_s=0.5), seed=9):
            writer.write(key, payload, log_ns)
    return path


@pytest.fixture
def content() -> dict[str, Any]:
    with open(LAYOUT_PATH, encoding="utf-8") as f:
        return json.load(f)["content"]


def _panels(content: dict[str, Any]) -> list[dict[str, Any]]:
    if content["type"] == "split":
        return [p for item in content["items"] for p in _panels(item["content"])]
    return [content]


@pytest.mark.parametrize("camera", sorted(LAYOUT_PATHS))
def test_the_kept_layouts_are_the_ones_the_code_generates(camera: str):
    kept = Path(LAYOUT_PATHS[camera]).read_text(encoding="utf-8")
    assert kept == layout_json(keys.DEFAULT_VEHICLE, camera)


def test_the_video_layout_shows_the_drones_h264_and_no_simulated_pose():
    with open(LAYOUT_PATHS["video"], encoding="utf-8") as f:
        panels = _panels(json.load(f)["content"])
    (image,) = [p for p in panels if p["panelType"] == "Image"]
    assert image["config"]["imageMode"]["imageTopic"] == "helipad/bebop1/camera/video"
    assert not [p for p in panels if p["panelType"] == "ThreeDee"]
    assert "pose" not in json.dumps(panels)


def test_every_topic_and_path_of_the_layout_is_in_a_recording(content, recording):
    assert check_layout(content, recording) == []
    assert main(["--check", str(recording)]) == 0


def test_the_layout_shows_the_camera_overlays_plots_and_states(content):
    refs = list(references(content))
    by_panel = {p["panelType"]: p for p in _panels(content)}
    image = by_panel["Image"]["config"]["imageMode"]
    assert image["imageTopic"] == "view/bebop1/camera"
    assert set(image["annotations"]) == {"view/bebop1/detection", "view/bebop1/track"}
    plotted = " ".join(r.path for r in refs if r.numeric)
    for field in ("error_norm", "z_m", "translation.z", "vx_mps", "vy_mps", "vz_mps"):
        assert field in plotted, field
    states = {r.topic + r.path for r in refs if r.panel.startswith("phase")}
    assert states == {
        "view/bebop1/phase.message",
        "view/bebop1/track.texts[0].text",
        "view/bebop1/state.message",
    }
    # the live view advertises every topic the layout needs
    live = {views.view_topic("bebop1", suffix) for suffix in views.VIEW_SCHEMAS}
    assert {r.topic for r in refs if r.topic} <= live


def _mutated(content: dict[str, Any], panel_type: str, edit) -> dict[str, Any]:
    out = copy.deepcopy(content)
    panel = next(p for p in _panels(out) if p["panelType"] == panel_type)
    edit(panel["config"])
    return out


@pytest.mark.parametrize(
    ("panel_type", "edit", "match"),
    [
        (
            "Image",
            lambda c: c["imageMode"].update(imageTopic="view/bebop1/camra"),
            "view/bebop1/camra: no such channel",
        ),
        (
            "Image",
            lambda c: c["imageMode"].update(imageTopic="view/bebop1/track"),
            "schema is foxglove.ImageAnnotations, the panel needs foxglove.CompressedImage",
        ),
        (
            "Plot",
            lambda c: c["paths"][0].update(value=c["paths"][0]["value"].replace("joints", "joint")),
            "'joint' is not a field of foxglove.JointStates",
        ),
        (
            "Plot",
            lambda c: c["paths"][0].update(
                value=c["paths"][0]["value"].replace("error_norm", "eror_norm")
            ),
            "gives no value on any of",
        ),
        (
            "Plot",
            lambda c: c["paths"][0].update(value=c["paths"][0]["value"].replace("name==", "nam==")),
            "filter field 'nam' is not a field of foxglove.JointState",
        ),
        (
            "Plot",
            lambda c: c["paths"][0].update(value="view/bebop1/phase.message"),
            "not numbers",
        ),
        (
            "Log",
            lambda c: c.update(topicToRender="view/bebop1/pose"),
            "the panel needs foxglove.Log",
        ),
        ("ThreeDee", lambda c: c.update(followTf="map"), "no FrameTransform names frame 'map'"),
    ],
)
def test_the_check_names_what_does_not_match(content, recording, panel_type, edit, match):
    problems = check_layout(_mutated(content, panel_type, edit), recording)
    assert len(problems) == 1 and match in problems[0], problems


def test_a_panel_the_check_does_not_know_is_refused_not_skipped(content, recording):
    bad = copy.deepcopy(content)
    _panels(bad)[0]["panelType"] = "Map"
    with pytest.raises(ValueError, match="'Map' is not one the check knows"):
        check_layout(bad, recording)


def test_an_old_recording_lacks_what_the_new_views_added(content, tmp_path, capsys):
    problems = check_layout(content, OLD_FORMAT)
    assert any("view/bebop1/pose.translation.z: no such channel" in p for p in problems)
    assert any("view/bebop1/phase.message: no such channel" in p for p in problems)
    assert main(["--check", str(OLD_FORMAT)]) == 1
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(b"not a recording")
    assert main(["--check", str(cut)]) == 2
    assert "layout check:" in capsys.readouterr().err
