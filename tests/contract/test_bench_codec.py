"""``helipad bench codec`` runs and reports figures for both payloads."""

from __future__ import annotations

import json

from services.cli import main


def test_bench_codec_prints_median_and_p95_as_json(capsys):
    assert main(["bench", "codec", "--iterations", "30", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    data = json.loads(lines[-1])
    assert data["machine"] == lines[0]
    assert data["image_856x480_mono8"]["bytes"] > 856 * 480
    for label in ("image_856x480_mono8", "velocity_command"):
        for case in ("encode", "decode", "encode_decode"):
            stats = data[label][case]
            assert 0 < stats["median_us"] <= stats["p95_us"]
