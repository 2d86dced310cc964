"""``config/helipad.yaml`` holds only what differs from the code's defaults.

A default restated in the file would override a later change of that default in the code
without anyone noticing (compose runs every service with the file).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from services.cli.commands.config import SERVICE_SETTINGS, settings_class
from services.common.settings import explain_settings

CONFIG = Path(__file__).resolve().parents[2] / "config" / "helipad.yaml"


def restated_defaults(path: Path) -> list[str]:
    """``service.field`` of every value ``path`` sets to the code's own default."""
    found = []
    for service in SERVICE_SETTINGS:
        cls = settings_class(service)
        settings, sources = explain_settings(cls, service=service, file=path, env={})
        defaults = cls()
        for f in dataclasses.fields(cls):
            from_file = sources[f.name].startswith("file ")
            if from_file and getattr(settings, f.name) == getattr(defaults, f.name):
                found.append(f"{service}.{f.name}")
    return found


def test_the_shipped_settings_file_restates_no_default():
    assert restated_defaults(CONFIG) == []


def test_a_restated_default_is_found_at_the_top_level_and_in_a_section(tmp_path):
    path = tmp_path / "helipad.yaml"
    path.write_text(
        "log_level: INFO\n"
        "bebop_bridge: {watchdog_s: 0.3, backend: bebop}\n"
        "tracker: {pad: paper, search_hz: 2.0}\n"
        "ibvs: {max_speed_xy_mps: 0.5}\n"
    )
    found = restated_defaults(path)
    assert "bebop_bridge.watchdog_s" in found and "tracker.pad" in found
    assert "recorder.log_level" in found and "ibvs.log_level" in found
    assert not {"bebop_bridge.backend", "tracker.search_hz", "ibvs.max_speed_xy_mps"} & set(found)
