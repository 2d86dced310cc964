"""``helipad bench recording`` runs a short round end to end (a smoke test, no figures
are judged): every mode flies, the recorded one has a size, the JSON line closes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(240)
def test_a_short_round_without_and_with_a_recording_prints_its_table_and_json() -> None:
    args = ["--repeat", "1", "--seconds", "2", "--modes", "none,h264", "--json"]
    done = subprocess.run(
        [sys.executable, "-m", "services.cli", "bench", "recording", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.strip().splitlines()
    assert any(line.startswith("difference against no recording") for line in lines)
    out = json.loads(lines[-1])
    runs = {r["mode"]: r for r in out["runs"]}
    assert set(runs) == {"none", "h264"}
    assert runs["none"]["mb_per_min"] is None and runs["h264"]["mb_per_min"] > 0
    assert runs["h264"]["recorder_cpu_pct"] is not None and runs["none"]["skipped"] is not None
    assert set(out["summary"]["diff"]) == {"h264"}
