"""``helipad config show``: effective settings of each service and the layer each came from."""

from __future__ import annotations

import json

from services.cli import main
from services.cli.commands.config import SERVICE_SETTINGS, settings_class


def test_every_listed_service_has_a_settings_class():
    for service in SERVICE_SETTINGS:
        assert "vehicle" in settings_class(service).__dataclass_fields__


def test_show_names_default_file_env_and_flag_sources(tmp_path, capsys, monkeypatch):
    f = tmp_path / "helipad.yaml"
    f.write_text("log_level: DEBUG\nibvs:\n  law: paper\n")
    monkeypatch.setenv("HELIPAD_IBVS_MAX_VZ_MPS", "0.3")
    assert (
        main(
            [
                "config",
                "show",
                "--service",
                "ibvs",
                "--settings",
                str(f),
                "--json",
                "--",
                "--land-error",
                "0.05",
            ]
        )
        == 0
    )
    shown = json.loads(capsys.readouterr().out)["ibvs"]
    assert shown["law"] == {"value": "paper", "source": f"file {f}"}
    assert shown["log_level"]["source"] == f"file {f}"
    assert shown["max_vz_mps"] == {"value": 0.3, "source": "env $HELIPAD_IBVS_MAX_VZ_MPS"}
    assert shown["land_error"] == {"value": 0.05, "source": "flag --land-error"}
    assert shown["mount_offset_m"] == {"value": [0.1, 0.0, 0.0], "source": "default"}


def test_show_lists_every_service_in_a_table(tmp_path, capsys):
    f = tmp_path / "helipad.yaml"
    f.write_text("status_period_s: 2.0\n")
    assert main(["config", "show", "--settings", str(f)]) == 0
    out = capsys.readouterr().out
    for service in SERVICE_SETTINGS:
        assert f"[{service}]" in out
    assert f"file {f}" in out and "default" in out


def test_bad_settings_and_flags_get_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("ibvs:\n  max_speed_xy_mps: -1\n")
    assert main(["config", "show", "--service", "ibvs", "--settings", str(bad)]) == 1
    assert main(["config", "show", "--service", "ibvs", "--", "--bogus", "1"]) == 1
    assert main(["config", "show", "--", "--land-error", "1"]) == 2
    (tmp_path / "broken.yaml").write_text("ibvs: [")
    assert main(["config", "show", "--settings", str(tmp_path / "broken.yaml")]) == 1
    err = capsys.readouterr().err
    assert "max_speed_xy_mps: must be in (0, 5]" in err
    assert "unknown flag(s) for ibvs: --bogus 1" in err
    assert "need --service" in err and "not valid YAML" in err
    assert "Traceback" not in err
