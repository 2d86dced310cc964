import json
import subprocess
import sys

from services.cli import main


def test_help_lists_registered_commands(capsys):
    try:
        main(["--help"])
    except SystemExit as exc:
        assert exc.code == 0
    out = capsys.readouterr().out
    for name in ("version", "bench", "up"):
        assert name in out


def test_version_json(capsys):
    assert main(["version", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["helipad"]


def test_console_script_runs_as_module():
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0
    assert proc.stdout.startswith("helipad ")
