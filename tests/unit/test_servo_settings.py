"""One settings object for the servo and the landing: defaults, layers, ranges, the live service."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import yaml

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.ibvs import BEBOP2_MOUNT, CameraMount, Gain, IbvsParams
from helipad.landing import LandingParams
from helipad.pad import get_profile
from helipad.servo_settings import LAWS, ServoSettings, ibvs_params_for_law
from schemas import Altitude, CameraInfo, Track, VehicleState
from schemas.messages import corners_from_array
from services.common.settings import explain_settings, resolve_settings
from services.common.testing import FakeNode
from services.ibvs.service import IbvsSettings, run

ROOT = Path(__file__).resolve().parents[2]
PAD = get_profile("paper")
NS = 1_000_000_000


def test_defaults_are_the_librarys_own_parameter_sets():
    s = ServoSettings()
    assert s.ibvs_params() == IbvsParams()
    assert s.landing_params() == LandingParams()
    assert s.mount() == BEBOP2_MOUNT
    servo_fields = {f.name for f in fields(ServoSettings)}
    assert {f.name for f in fields(LandingParams)} <= servo_fields  # every threshold settable


@pytest.mark.parametrize("law", LAWS)
def test_a_law_is_a_preset_of_the_law_dependent_options(law):
    assert ServoSettings(law=law).ibvs_params() == ibvs_params_for_law(law)


def test_options_given_override_the_laws_values():
    s = ServoSettings(
        law="paper",
        integral_gain=0.3,
        max_speed_xy_mps=0.4,
        mount_offset_m=(0.05, 0.0, -0.01),
        mount_yaw_deg=90.0,
    )
    p = s.ibvs_params()
    assert p.integral_gain == 0.3 and p.interaction == "current" and p.gain == Gain.constant(1.0)
    assert p.max_velocity == (0.4, 0.4, 0.5, 0.8)
    assert p.mount == CameraMount((0.05, 0.0, -0.01), np.pi / 2)
    assert ServoSettings(gain_at_zero=0.7, gain_at_infinity=0.7).gain() == Gain.constant(0.7)
    assert ServoSettings(gain_at_zero=2.0).gain() == Gain.adaptive(2.0, 0.8, 5.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_speed_xy_mps", 0.0),
        ("max_vz_mps", 9.0),
        ("gain_at_zero", -1.0),
        ("reference_altitude_m", 0.1),
        ("mount_yaw_deg", 270.0),
        ("land_error", -0.1),
        ("integral_gain", float("nan")),
    ],
)
def test_an_out_of_range_setting_is_rejected_by_name(field, value):
    with pytest.raises(ValueError, match=f"^{field}: must be in"):
        ServoSettings(**{field: value})


def test_inconsistent_and_unknown_settings_are_rejected_by_name(tmp_path):
    with pytest.raises(ValueError, match="land_altitude_m"):
        ServoSettings(land_altitude_m=0.9)
    with pytest.raises(ValueError, match="gain_at_zero"):
        ServoSettings(gain_at_zero=0.5)  # below the law's λ(∞) = 0.8
    with pytest.raises(ValueError, match=r"^law: must be one of"):
        ServoSettings(law="fastest")
    with pytest.raises(ValueError, match="mount_offset_m"):
        ServoSettings(mount_offset_m=(0.1, 0.0))
    bad = tmp_path / "s.yaml"
    bad.write_text("ibvs:\n  max_sped_xy_mps: 0.3\n")
    with pytest.raises(ValueError, match=r"unknown setting ibvs\.max_sped_xy_mps"):
        resolve_settings(IbvsSettings, service="ibvs", file=bad, env={})
    with pytest.raises(ValueError, match=r"\$HELIPAD_IBVS_MAX_VZ_MPS"):
        resolve_settings(IbvsSettings, service="ibvs", env={"HELIPAD_IBVS_MAX_VZ_MPS": "fast"})


def test_each_layer_is_named_as_the_source_of_its_values(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("ibvs:\n  law: paper\n  max_vz_mps: 0.3\n")
    s, src = explain_settings(
        IbvsSettings,
        service="ibvs",
        file=f,
        env={"HELIPAD_IBVS_MAX_VZ_MPS": "0.2"},
        flags={"land_error": "0.05"},
    )
    assert (s.law, s.max_vz_mps, s.land_error) == ("paper", 0.2, 0.05)
    assert src["law"] == f"file {f}" and src["max_vz_mps"] == "env $HELIPAD_IBVS_MAX_VZ_MPS"
    assert src["land_error"] == "flag --land-error" and src["dwell_s"] == "default"


def _track(seq: int, stamp_ns: int, x_m: float, z_m: float) -> Track:
    uv = project_pad_points(BEBOP2, CameraPose(x_m, 0.0, z_m, 0.0), PadPose(), PAD.corners_m())
    return Track(stamp_ns, seq, "tracking", "", (0.0, 0.0, 1.0, 1.0), corners_from_array(uv), 0)


def _fly(settings: IbvsSettings) -> float:
    """The fastest horizontal command the service gives over a pad 1.2 m off, m/s."""
    node = FakeNode("ibvs")
    node.feed("camera/info", CameraInfo.from_intrinsics(BEBOP2, 0, "sim"))
    node.feed("state", VehicleState(0, "flying", 90.0, "sim", True))
    node.feed("altitude", Altitude(0, 0, 3.0, "sim"))
    for seq in range(10):
        node.feed("track", _track(seq, seq * NS // 30, 1.2, 3.0))
    run(node, settings)
    cmds = node.published("cmd/velocity")
    assert len(cmds) == 10
    return max(float(np.hypot(c.vx_mps, c.vy_mps)) for c in cmds)


def test_a_speed_limit_in_config_helipad_yaml_reaches_the_live_service(tmp_path):
    doc = yaml.safe_load((ROOT / "config" / "helipad.yaml").read_text())
    doc.setdefault("ibvs", {})["max_speed_xy_mps"] = 0.3
    path = tmp_path / "helipad.yaml"
    path.write_text(yaml.safe_dump(doc))
    limited = resolve_settings(IbvsSettings, service="ibvs", env={"HELIPAD_SETTINGS": str(path)})
    default = resolve_settings(
        IbvsSettings, service="ibvs", file=ROOT / "config" / "helipad.yaml", env={}
    )
    assert _fly(default) > 0.5  # a far pad: the default 1 m/s bound is what limits
    assert _fly(limited) == pytest.approx(0.3, abs=1e-6)


def test_the_service_process_rejects_a_bad_setting_in_its_file_by_name(tmp_path):
    bad = tmp_path / "helipad.yaml"
    bad.write_text("ibvs:\n  max_speed_xy_mps: 40\n")
    proc = subprocess.run(
        [sys.executable, "-m", "services.ibvs", "--settings", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "max_speed_xy_mps: must be in (0, 5]" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_delay_compensation_settings_reach_the_landing_logic_and_are_checked_by_name():
    lp = ServoSettings(compensate_delay=False, max_feature_age_s=0.3).landing_params()
    assert lp.compensate_delay is False and lp.max_feature_age_s == 0.3
    assert ServoSettings().landing_params().compensate_delay is True  # on by default
    with pytest.raises(ValueError, match="max_feature_age_s"):
        ServoSettings(max_feature_age_s=0.0)
    with pytest.raises(ValueError, match="command_delay_s"):
        ServoSettings(command_delay_s=-1.0)
