"""Building zenoh.Config from the standard flags, ZENOH_CONFIG and --config."""

from __future__ import annotations

import argparse
import json

import pytest

from services.common.zenoh_config import (
    add_zenoh_args,
    build_config,
    config_from_args,
    validate_endpoint,
    zenoh_argv,
)


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    return parser.parse_args(argv)


def _get(config, key: str):
    return json.loads(config.get_json(key))


def test_flags_set_mode_endpoints_and_scouting():
    args = _parse(
        [
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:7447",
            "--connect",
            "tcp/10.0.0.2:7448",
            "--listen",
            "tcp/127.0.0.1:0",
            "--no-multicast-scouting",
        ]
    )
    config = config_from_args(args, env={})
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7448"]
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _get(config, "scouting/multicast/enabled") is False


def test_no_flags_leave_zenoh_defaults():
    config = config_from_args(_parse([]), env={})
    assert _get(config, "mode") in (None, "peer")
    assert _get(config, "scouting/multicast/enabled") is not False


def test_zenoh_config_env_file_is_the_base(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/192.168.1.5:7447"] } } // c\n')
    config = config_from_args(_parse([]), env={"ZENOH_CONFIG": str(f)})
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/192.168.1.5:7447"]


def test_config_flag_replaces_the_env_file_and_explicit_flags_win(tmp_path):
    env_file = tmp_path / "env.json5"
    env_file.write_text('{ mode: "client", connect: { endpoints: ["tcp/192.168.1.5:7447"] } }')
    flag_file = tmp_path / "flag.json5"
    flag_file.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:9000"] } }')
    env = {"ZENOH_CONFIG": str(env_file)}

    from_file = config_from_args(_parse(["--config", str(flag_file)]), env=env)
    assert _get(from_file, "mode") == "router"
    assert _get(from_file, "connect/endpoints") == []  # the env file is not merged in

    overridden = config_from_args(
        _parse(["--config", str(flag_file), "--mode", "peer", "--listen", "tcp/127.0.0.1:9001"]),
        env=env,
    )
    assert _get(overridden, "mode") == "peer"
    assert _get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:9001"]


@pytest.mark.parametrize(
    "endpoint",
    ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/:7447", "tcp/127.0.0.1:70000", "tcp/host:port", ""],
)
def test_malformed_endpoint_is_a_value_error_naming_the_flag(endpoint):
    with pytest.raises(ValueError, match="--connect: malformed endpoint"):
        config_from_args(_parse(["--connect", endpoint]), env={})


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "udp/10.0.0.1:7447#iface=eth0", "unixsock-stream/x.s"],
)
def test_wellformed_endpoints_pass(endpoint):
    assert validate_endpoint(endpoint) == endpoint


def test_missing_config_file_names_its_source(tmp_path):
    missing = tmp_path / "nope.json5"
    with pytest.raises(ValueError, match=r"--config: .*does not exist"):
        config_from_args(_parse(["--config", str(missing)]), env={})
    with pytest.raises(ValueError, match=r"ZENOH_CONFIG: .*does not exist"):
        config_from_args(_parse([]), env={"ZENOH_CONFIG": str(missing)})


def test_unparseable_config_file_is_a_value_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="cannot parse Zenoh config file"):
        config_from_args(_parse(["--config", str(bad)]), env={})


def test_config_file_with_an_invalid_value_is_a_value_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "satellite" }')
    with pytest.raises(ValueError, match="cannot parse"):
        config_from_args(_parse(["--config", str(bad)]), env={})


def test_bad_mode_is_rejected_by_the_parser_and_the_builder():
    with pytest.raises(SystemExit):
        _parse(["--mode", "satellite"])
    with pytest.raises(ValueError, match="--mode"):
        build_config(mode="satellite", env={})


def test_zenoh_argv_reproduces_the_same_config(tmp_path):
    argv = zenoh_argv(
        mode="client", connect=["tcp/127.0.0.1:7447"], listen=[], no_multicast_scouting=True
    )
    a = config_from_args(_parse(argv), env={})
    b = build_config(
        mode="client", connect=["tcp/127.0.0.1:7447"], multicast_scouting=False, env={}
    )
    for key in ("mode", "connect/endpoints", "listen/endpoints", "scouting/multicast/enabled"):
        assert _get(a, key) == _get(b, key)


def test_example_router_config_parses():
    from pathlib import Path

    from services.common.zenoh_config import load_config_file

    path = Path(__file__).resolve().parents[2] / "config" / "router.json5"
    config = load_config_file(path)
    assert _get(config, "mode") == "router"
    assert _get(config, "access_control/enabled") is True


def test_without_a_file_the_data_queue_holds_two_raw_frames():
    from services.common.zenoh_config import TX_DATA_QUEUE_BATCHES

    config = config_from_args(_parse([]), env={})
    batches = _get(config, "transport/link/tx/queue/size/data")
    assert batches == TX_DATA_QUEUE_BATCHES
    batch_bytes = _get(config, "transport/link/tx/batch_size")
    assert batches * batch_bytes >= 2 * 856 * 480  # two mono8 frames fit


@pytest.mark.parametrize("name", ["router.json5", "air-router.json5", "ground-router.json5"])
def test_shipped_config_files_size_the_queue_like_the_default(name):
    from pathlib import Path

    from services.common.zenoh_config import TX_DATA_QUEUE_BATCHES, load_config_file

    config = load_config_file(Path(__file__).resolve().parents[2] / "config" / name)
    assert _get(config, "transport/link/tx/queue/size/data") == TX_DATA_QUEUE_BATCHES


def test_a_config_file_keeps_its_own_queue_size(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text("{ transport: { link: { tx: { queue: { size: { data: 4 } } } } } }\n")
    config = config_from_args(_parse([]), env={"ZENOH_CONFIG": str(f)})
    assert _get(config, "transport/link/tx/queue/size/data") == 4


def test_cert_key_ca_flags_make_a_mutual_tls_config(tmp_path):
    for name in ("c.pem", "k.pem", "ca.pem"):
        (tmp_path / name).write_text("x")
    args = _parse(
        [
            "--cert",
            str(tmp_path / "c.pem"),
            "--key",
            str(tmp_path / "k.pem"),
            "--ca",
            str(tmp_path / "ca.pem"),
            "--connect",
            "tls/127.0.0.1:7448",
        ]
    )
    tls = _get(config_from_args(args, env={}), "transport/link/tls")
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert tls["connect_certificate"] == tls["listen_certificate"] == str(tmp_path / "c.pem")
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--cert", "{d}/c.pem"], "--key: missing"),
        (["--cert", "{d}/c.pem", "--key", "{d}/c.pem", "--ca", "{d}/nope.pem"], "--ca: no file"),
    ],
)
def test_partial_or_missing_tls_files_name_the_flag(tmp_path, argv, message):
    (tmp_path / "c.pem").write_text("x")
    args = _parse([a.format(d=tmp_path) for a in argv])
    with pytest.raises(ValueError, match=message):
        config_from_args(args, env={})
