"""``helipad replay ... --json`` run as a user runs it, for the replay tests."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def replay_cli(*argv: str, env: dict[str, str] | None = None) -> tuple[int, dict, str]:
    """Exit code, the last line of JSON and the whole stdout of ``helipad replay``."""
    full_env = {**os.environ, **(env or {})}
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "replay", *argv, "--json"],
        capture_output=True,
        text=True,
        timeout=100,
        cwd=REPO,
        env=full_env,
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    return proc.returncode, json.loads(lines[-1]), proc.stdout
