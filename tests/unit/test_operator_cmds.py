"""``helipad cmd``: usage errors exit 2, no bridge exits 1, every message it can send."""

from __future__ import annotations

import json

import pytest

from schemas import BY_SCHEMA, decode, encode
from services.cli import main
from services.cli.commands.cmd import ACTIONS, _command


@pytest.mark.parametrize(
    "argv",
    [
        ["cmd"],
        ["cmd", "hovr"],
        ["cmd", "hover", "--vehicle", "a/b"],
        ["cmd", "hover", "--timeout", "0"],
        ["cmd", "hover", "--timeout", "nan"],
        ["cmd", "hover", "--connect", "tcp/127.0.0.1"],  # no port
        ["cmd", "hover", "--mode", "satellite"],
        ["cmd", "land", "--reason", "x" * 300],  # longer than a reason may be
    ],
)
def test_usage_errors_exit_2_before_touching_the_network(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as info:
        raise SystemExit(main(argv))
    assert info.value.code == 2
    assert capsys.readouterr().err


def test_no_bridge_exits_1_with_a_json_line_saying_so(capsys) -> None:
    # A lone peer session (no scouting, no endpoint): nobody holds the bridge's token.
    code = main(
        [
            "cmd",
            "hover",
            "--mode",
            "peer",
            "--no-multicast-scouting",
            "--vehicle",
            "nobody",
            "--timeout",
            "0.3",
        ]
    )
    out = capsys.readouterr()
    assert code == 1
    result = json.loads(out.out.strip().splitlines()[-1])
    assert result["ok"] is False and result["acknowledged"] is False
    assert "no bridge" in result["error"] and "no bridge" in out.err


@pytest.mark.parametrize("action", ACTIONS)
def test_each_action_sends_its_own_message_with_a_stamp_and_reason(action: str) -> None:
    msg = _command(action, None)
    assert type(msg).__name__.lower() == f"{action}command"
    assert msg.stamp_ns > 1_600_000_000 * 10**9 and action in msg.reason  # wall clock, ns
    assert decode(encode(msg), BY_SCHEMA[type(msg).SCHEMA]) == msg
    assert _command(action, "smoke in the field").reason == "smoke in the field"
