"""``helipad schemas`` prints parseable schemas and the key table."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest

from schemas import MESSAGE_TYPES, Track, jsonschema_for
from schemas.keys import KEYS
from services.cli import main


def _last_json(capsys) -> Any:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_json_prints_every_schema_on_one_line(capsys):
    assert main(["schemas", "--json"]) == 0
    data = _last_json(capsys)
    assert set(data) == {t.SCHEMA for t in MESSAGE_TYPES}
    assert data["helipad.Track"] == jsonschema_for(Track)


def test_default_output_is_indented_json(capsys):
    assert main(["schemas"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") > 100
    assert set(json.loads(out)) == {t.SCHEMA for t in MESSAGE_TYPES}


@pytest.mark.parametrize("name", ["helipad.Track", "Track", "track"])
def test_one_schema_by_schema_class_or_key_name(capsys, name):
    assert main(["schemas", "--json", name]) == 0
    assert _last_json(capsys) == jsonschema_for(Track)


def test_unknown_name_fails_with_a_message(capsys):
    assert main(["schemas", "nope"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "unknown message 'nope'" in captured.err


def test_keys_json_lists_the_table(capsys):
    assert main(["schemas", "--keys", "--json", "--vehicle", "bebop7"]) == 0
    rows = _last_json(capsys)
    assert [r["key"] for r in rows] == [f"helipad/bebop7/{k.name}" for k in KEYS]
    assert [r["schema"] for r in rows] == [k.msg_type.SCHEMA for k in KEYS]


def test_keys_with_a_bad_vehicle_fails_cleanly(capsys):
    assert main(["schemas", "--keys", "--vehicle", "a/b"]) == 2
    assert "vehicle" in capsys.readouterr().err


def test_console_entry_prints_parseable_json():
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "schemas", "--json", "camera/image"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["title"] == "helipad.CameraImage"
