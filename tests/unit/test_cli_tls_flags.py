"""The TLS flags of ``helipad cmd`` and ``helipad up``: broken input gets one line, exit 2."""

from __future__ import annotations

import pytest

from services.cli import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["cmd", "status", "--cert", "{d}/missing.pem", "--key", "{d}/k", "--ca", "{d}/ca"],
            "--cert: no file",
        ),
        (["cmd", "hover", "--cert", "{d}/c.pem"], "--key: missing"),
        (["up", "--insecure"], "--insecure and --certs go with --split"),
        (["up", "--split", "--insecure", "--certs", "{d}"], "--insecure or --certs, not both"),
        (["up", "--split", "--certs", "{d}/nope"], "--certs: no directory"),
        (["up", "--split", "--certs", "{d}"], "lacks ca.pem, air.pem"),
    ],
)
def test_broken_tls_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "c.pem").write_text("x")
    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
