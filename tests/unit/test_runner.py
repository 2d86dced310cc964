"""The service runner without a bus: settings precedence, the node API on the
in-memory double, channels, rate-limited logging, signals and exit codes."""

from __future__ import annotations

import logging
import signal
import threading
from dataclasses import dataclass, replace

import pytest

from schemas import CameraImage, HoverCommand, Track, VelocityCommand, encode
from services.common.channels import Channel, Inbox, KeyCounters
from services.common.echo import EchoSettings
from services.common.echo import run as echo_run
from services.common.node import RateLimitedLog
from services.common.runner import EXIT_OK, EXIT_USAGE, run_service, stop_on_signals
from services.common.settings import ServiceSettings, resolve_settings
from services.common.testing import FakeNode, key_matches

# -- settings precedence -------------------------------------------------------------


@dataclass(frozen=True)
class DemoSettings(ServiceSettings):
    gain: float = 0.5
    max_speed_mps: float = 1.0
    enabled: bool = True
    name: str | None = None
    limits: tuple[float, ...] = (1.0, 2.0)


def test_defaults_apply_when_nothing_is_given():
    s = resolve_settings(DemoSettings, service="demo", env={})
    assert s == DemoSettings()
    assert s.vehicle == "bebop1"


def test_each_layer_overrides_the_one_below(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("gain: 0.7\nmax_speed_mps: 2\nvehicle: filecopter\n")
    file_only = resolve_settings(DemoSettings, service="demo", file=f, env={})
    assert (file_only.gain, file_only.max_speed_mps, file_only.vehicle) == (0.7, 2.0, "filecopter")

    env = {"HELIPAD_GAIN": "0.8", "HELIPAD_VEHICLE": "envcopter"}
    with_env = resolve_settings(DemoSettings, service="demo", file=f, env=env)
    assert (with_env.gain, with_env.max_speed_mps, with_env.vehicle) == (0.8, 2.0, "envcopter")

    flags = {"gain": "0.9"}
    with_flags = resolve_settings(DemoSettings, service="demo", file=f, env=env, flags=flags)
    assert (with_flags.gain, with_flags.max_speed_mps, with_flags.vehicle) == (
        0.9,
        2.0,
        "envcopter",
    )


def test_service_section_and_service_env_win_over_the_shared_ones(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("gain: 0.7\ndemo:\n  gain: 0.6\nother:\n  unrelated_key: 3\n")
    assert resolve_settings(DemoSettings, service="demo", file=f, env={}).gain == 0.6
    env = {"HELIPAD_GAIN": "0.1", "HELIPAD_DEMO_GAIN": "0.2"}
    assert resolve_settings(DemoSettings, service="demo", file=f, env=env).gain == 0.2


def test_settings_file_from_env_variable(tmp_path):
    f = tmp_path / "s.json"
    f.write_text('{"gain": 0.3}')
    assert (
        resolve_settings(DemoSettings, service="demo", env={"HELIPAD_SETTINGS": str(f)}).gain == 0.3
    )


@pytest.mark.parametrize(
    ("text", "expected"),
    [("true", True), ("1", True), ("yes", True), ("off", False), ("0", False), ("False", False)],
)
def test_booleans_parse_from_strings(text, expected):
    s = resolve_settings(DemoSettings, service="demo", env={"HELIPAD_ENABLED": text})
    assert s.enabled is expected


def test_optional_and_tuple_fields_parse():
    env = {"HELIPAD_NAME": "none", "HELIPAD_LIMITS": "0.5, 1.5,3"}
    s = resolve_settings(DemoSettings, service="demo", env=env)
    assert s.name is None and s.limits == (0.5, 1.5, 3.0)
    assert resolve_settings(DemoSettings, service="demo", env={"HELIPAD_NAME": "x"}).name == "x"


@pytest.mark.parametrize(
    ("env", "match"),
    [
        ({"HELIPAD_GAIN": "fast"}, r"\$HELIPAD_GAIN: expected float"),
        ({"HELIPAD_ENABLED": "maybe"}, r"\$HELIPAD_ENABLED: expected a boolean"),
        ({"HELIPAD_VEHICLE": "a/b"}, "vehicle"),
        ({"HELIPAD_STATUS_PERIOD_S": "-1"}, "status_period_s"),
    ],
)
def test_bad_environment_values_are_value_errors_naming_the_variable(env, match):
    with pytest.raises(ValueError, match=match):
        resolve_settings(DemoSettings, service="demo", env=env)


def test_bad_settings_files_are_value_errors_naming_the_file(tmp_path):
    typo = tmp_path / "typo.yaml"
    typo.write_text("gian: 0.5\n")
    with pytest.raises(ValueError, match="unknown setting 'gian'"):
        resolve_settings(DemoSettings, service="demo", file=typo, env={})
    section_typo = tmp_path / "section.yaml"
    section_typo.write_text("demo:\n  gian: 0.5\n")
    with pytest.raises(ValueError, match=r"unknown setting demo\.gian"):
        resolve_settings(DemoSettings, service="demo", file=section_typo, env={})
    wrong_type = tmp_path / "type.yaml"
    wrong_type.write_text("enabled: 3\n")
    with pytest.raises(ValueError, match="enabled: expected bool"):
        resolve_settings(DemoSettings, service="demo", file=wrong_type, env={})
    broken = tmp_path / "broken.yaml"
    broken.write_text("gain: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        resolve_settings(DemoSettings, service="demo", file=broken, env={})
    with pytest.raises(ValueError, match="cannot read"):
        resolve_settings(DemoSettings, service="demo", file=tmp_path / "missing.yaml", env={})


def test_command_line_flags_take_precedence_through_run_service_parser(tmp_path, monkeypatch):
    from services.common.runner import build_service_parser
    from services.common.settings import settings_from_args

    f = tmp_path / "s.yaml"
    f.write_text("gain: 0.7\nenabled: true\n")
    monkeypatch.setenv("HELIPAD_GAIN", "0.8")
    parser = build_service_parser("demo", DemoSettings)
    args = parser.parse_args(["--settings", str(f), "--gain", "0.9", "--no-enabled"])
    s = settings_from_args(DemoSettings, args, service="demo")
    assert (s.gain, s.enabled) == (0.9, False)
    args = parser.parse_args(["--settings", str(f)])  # flags not given do not override
    assert settings_from_args(DemoSettings, args, service="demo").gain == 0.8


# -- the node API on the in-memory double -----------------------------------------------


def _frame(seq: int) -> CameraImage:
    return CameraImage(
        stamp_ns=seq * 33_000_000, seq=seq, width_px=4, height_px=2, encoding="mono8", data=bytes(8)
    )


def _cmd(seq: int) -> VelocityCommand:
    return VelocityCommand(
        stamp_ns=seq, seq=seq, vx_mps=0.1, vy_mps=0.0, vz_mps=0.0, yaw_rate_radps=0.0
    )


def test_latest_subscription_keeps_the_newest_and_counts_the_rest():
    node = FakeNode("demo")
    frames = node.subscribe("camera/image", CameraImage)
    for seq in range(5):
        node.feed("camera/image", _frame(seq))
    assert node.wait(timeout_s=None)  # plays one item at a time until something is pending
    while node.script_left:  # deliver the rest while nobody reads
        node._play_one(None)
    got = frames.try_recv()
    assert got is not None and got.seq == 4
    assert frames.try_recv() is None
    assert frames.counters.received == 5 and frames.counters.dropped == 4


def test_fifo_subscription_is_bounded_and_drops_the_oldest():
    node = FakeNode("demo")
    cmds = node.subscribe("cmd/velocity", VelocityCommand, depth=3)
    for seq in range(5):
        node.feed("cmd/velocity", _cmd(seq))
    while node.script_left:
        node._play_one(None)
    assert [m.seq for m in cmds.drain()] == [2, 3, 4]
    assert cmds.counters.dropped == 2


def test_undecodable_payloads_are_counted_logged_once_and_skipped(caplog):
    node = FakeNode("demo")
    cmds = node.subscribe("cmd/velocity", VelocityCommand, depth=16)
    wrong_type = encode(_frame(0))  # a valid message, but not a VelocityCommand
    node.feed("cmd/velocity", b"\xc1garbage").feed("cmd/velocity", wrong_type)
    node.feed("cmd/velocity", b"").feed("cmd/velocity", _cmd(7))
    with caplog.at_level(logging.WARNING, logger="helipad.demo"):
        got = cmds.recv(timeout_s=1.0)
    assert got == _cmd(7)
    assert cmds.counters.undecodable == 3
    lines = [r.getMessage() for r in caplog.records if "undecodable" in r.getMessage()]
    assert len(lines) == 1  # rate-limited: one line for the burst
    assert "helipad/bebop1/cmd/velocity" in lines[0]
    assert "undecodable=3" in node.status_line()


def test_recv_times_out_on_scripted_time_and_then_receives():
    node = FakeNode("demo")
    cmds = node.subscribe("cmd/velocity", VelocityCommand)
    node.advance(0.3).feed("cmd/velocity", _cmd(1))
    assert cmds.recv(timeout_s=0.1) is None
    assert node.now_s() == pytest.approx(0.1)
    assert cmds.recv(timeout_s=0.5) == _cmd(1)
    assert node.now_s() == pytest.approx(0.3)
    assert cmds.recv(timeout_s=1.0) is None and not node.ok()  # script used up: stop


def test_publisher_encodes_and_checks_the_type():
    node = FakeNode("demo")
    pub = node.publisher("cmd/velocity", VelocityCommand)
    pub.put(_cmd(3))
    assert node.published("cmd/velocity") == [_cmd(3)]
    assert node.counters()["cmd/velocity"].published == 1
    with pytest.raises(TypeError, match="carries VelocityCommand"):
        pub.put(HoverCommand(stamp_ns=0, reason="x"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="carries Track"):
        node.publisher("track", VelocityCommand)
    with pytest.raises(ValueError, match="unknown key"):
        node.subscribe("camera/raw")


def test_liveliness_watch_follows_scripted_tokens():
    node = FakeNode("bridge")
    changes: list[bool] = []
    ibvs = node.watch_alive("ibvs", on_change=changes.append)
    assert not ibvs.alive
    node.set_alive("ibvs", True).advance(0.5).set_alive("ibvs", False)
    assert node.wait(timeout_s=1.0) and ibvs.alive
    node.sleep(1.0)
    assert not ibvs.alive and changes == [True, False]
    assert ibvs.changed_at_s == pytest.approx(0.5)


def test_echo_logic_republishes_every_valid_message_on_the_reply_vehicle():
    node = FakeNode("echo", "v1")
    track = Track(
        stamp_ns=1,
        seq=1,
        status="lost",
        reason="",
        bbox_uv=(0.0, 0.0, 0.0, 0.0),
        corners_uv=((0.0, 0.0),) * 12,
        detection_seq=-1,
    )
    node.feed("cmd/velocity", _cmd(1)).feed("track", track).feed("cmd/velocity", b"junk")
    node.feed("cmd/velocity", _cmd(2))
    echo_run(node, EchoSettings(vehicle="v1", reply_vehicle="v2"))
    out = FakeNode("reader", "v2")
    out._sent = node._sent  # read the echo's outputs under the reply vehicle's keys
    assert out.published("cmd/velocity") == [_cmd(1), _cmd(2)]
    assert out.published("track") == [track]
    assert node.totals().undecodable == 1


def test_feeding_something_else_than_a_message_or_bytes_is_a_type_error():
    with pytest.raises(TypeError, match="msg"):
        FakeNode().feed("cmd/velocity", {"vx_mps": 1.0})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt_s"):
        FakeNode().advance(-1.0)


@pytest.mark.parametrize(
    ("pattern", "key", "expected"),
    [
        ("helipad/a/track", "helipad/a/track", True),
        ("helipad/*/track", "helipad/b/track", True),
        ("helipad/a/**", "helipad/a/camera/image", True),
        ("helipad/**", "helipad", True),
        ("helipad/*/track", "helipad/a/b/track", False),
        ("helipad/a/track", "helipad/a/tracks", False),
    ],
)
def test_key_matching_of_the_double(pattern, key, expected):
    assert key_matches(pattern, key) is expected


# -- channels, rate limit ------------------------------------------------------------------


def test_channel_never_grows_past_its_depth_under_concurrent_pushes():
    inbox = Inbox()
    counters = KeyCounters()
    channel: Channel[int] = Channel(inbox, 4, counters)

    def pusher() -> None:
        for i in range(500):
            channel.push(i)

    threads = [threading.Thread(target=pusher) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(channel) == 4
    assert counters.received == 2000 and counters.dropped == 1996


def test_channel_depth_must_be_a_count_and_zero_never_drops():
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="depth"):
            Channel(Inbox(), bad, KeyCounters())  # type: ignore[arg-type]
    counters = KeyCounters()
    unbounded: Channel[int] = Channel(Inbox(), 0, counters)
    for i in range(1000):
        unbounded.push(i)
    assert len(unbounded) == 1000 and counters.dropped == 0


def test_rate_limited_log_reports_suppressed_lines(caplog):
    now = [0.0]
    log = RateLimitedLog(logging.getLogger("t.rate"), period_s=5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="t.rate"):
        assert log.warning("k", "first")
        assert not log.warning("k", "again")
        assert not log.warning("k", "again")
        assert log.warning("other", "another topic")
        now[0] = 6.0
        assert log.warning("k", "later")
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["first", "another topic", "later (2 similar suppressed)"]


# -- signals and exit codes --------------------------------------------------------------


def test_sigterm_stops_the_node_and_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    node = FakeNode("demo")
    with stop_on_signals() as stopper:
        stopper.attach(node)
        signal.raise_signal(signal.SIGTERM)
        assert not node.ok()
        assert node.stop_reason == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):  # a second signal interrupts stuck logic
            signal.raise_signal(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is before


def test_signal_before_attach_is_applied_on_attach():
    node = FakeNode("demo")
    with stop_on_signals() as stopper:
        signal.raise_signal(signal.SIGINT)  # its handler has run when this returns
        assert node.ok()
        stopper.attach(node)
        assert not node.ok() and node.stop_reason == "SIGINT"


def test_run_service_returns_usage_error_for_bad_flags_or_settings(capsys, monkeypatch):
    def never(node, settings):  # pragma: no cover - must not run
        raise AssertionError("logic ran")

    assert run_service("demo", never, DemoSettings, ["--connect", "tcp/x"]) == EXIT_USAGE
    assert "--connect: malformed endpoint" in capsys.readouterr().err
    assert run_service("demo", never, DemoSettings, ["--gain", "fast"]) == EXIT_USAGE
    assert "--gain: expected float" in capsys.readouterr().err
    monkeypatch.setenv("ZENOH_CONFIG", "/nonexistent/zenoh.json5")
    assert run_service("demo", never, DemoSettings, []) == EXIT_USAGE
    assert "ZENOH_CONFIG" in capsys.readouterr().err


def test_run_service_opens_a_real_session_runs_the_logic_and_closes(monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    seen = {}

    def logic(node, settings):
        seen["settings"] = settings
        seen["alive_key"] = node.alive_key
        node.publisher("cmd/hover", HoverCommand).put(HoverCommand(stamp_ns=0, reason="t"))
        seen["session"] = node.session

    argv = [
        "--no-multicast-scouting",
        "--vehicle",
        "unit",
        "--gain",
        "0.25",
        "--log-level",
        "WARNING",
    ]
    assert run_service("demo", logic, DemoSettings, argv) == EXIT_OK
    assert seen["settings"] == replace(
        DemoSettings(), vehicle="unit", gain=0.25, log_level="WARNING"
    )
    assert seen["alive_key"] == "helipad/unit/alive/demo"
    assert seen["session"].is_closed()


def test_run_service_reports_failure_when_the_logic_raises(monkeypatch, caplog):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    holder = {}

    def logic(node, settings):
        holder["session"] = node.session
        raise RuntimeError("boom")

    assert run_service("demo", logic, DemoSettings, ["--no-multicast-scouting"]) == 1
    assert holder["session"].is_closed()  # closed even though the logic crashed


def test_liveliness_is_declared_by_announce_only_never_by_receiving():
    node = FakeNode("demo")
    sub = node.subscribe("cmd/velocity", VelocityCommand)
    node.advance(0.1)
    sub.recv(timeout_s=0.05)
    node.wait(0.01)
    assert not node.announced  # receiving and waiting say nothing about readiness
    node.announce()
    assert node.announced
