"""The key-expression table is consistent and its keys are valid Zenoh keys."""

from __future__ import annotations

import pytest
import zenoh

from schemas import MESSAGE_TYPES, keys

NAMES = [spec.name for spec in keys.KEYS]


def test_every_message_type_has_exactly_one_key():
    carried = [spec.msg_type for spec in keys.KEYS]
    assert sorted(t.__name__ for t in carried) == sorted(t.__name__ for t in MESSAGE_TYPES)
    for t in MESSAGE_TYPES:
        assert keys.spec_for_type(t).msg_type is t


def test_key_names_are_unique():
    assert len(set(NAMES)) == len(NAMES)


def test_design_keys_are_all_present_with_separate_commands():
    assert set(NAMES) == {
        "camera/image",
        "camera/video",
        "camera/info",
        "camera/search",
        "altitude",
        "state",
        "bridge/status",
        "detection",
        "track",
        "ibvs/status",
        "cmd/velocity",
        "cmd/land",
        "cmd/takeoff",
        "cmd/hover",
        "cmd/resume",
        "cmd/emergency",
        "sim/truth",
    }


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("vehicle", ["bebop1", "drone_2", "a", "fleet.7-b"])
def test_key_expr_parses_back_to_its_vehicle_and_spec(name, vehicle):
    key = keys.key_expr(name, vehicle)
    assert key == f"helipad/{vehicle}/{name}"
    assert keys.spec_for_key_expr(key) == (vehicle, keys.spec_for(name))


def test_default_vehicle_is_bebop1():
    assert keys.key_expr("camera/image") == "helipad/bebop1/camera/image"


@pytest.mark.parametrize("name", NAMES)
def test_keys_are_canonical_zenoh_keys_inside_the_vehicle_wildcard(name):
    key = keys.key_expr(name, "bebop1")
    assert str(zenoh.KeyExpr.autocanonize(key)) == key
    assert zenoh.KeyExpr(keys.vehicle_wildcard("bebop1")).includes(zenoh.KeyExpr(key))
    assert zenoh.KeyExpr(keys.ALL_VEHICLES_WILDCARD).includes(zenoh.KeyExpr(key))
    assert not zenoh.KeyExpr(keys.vehicle_wildcard("bebop2")).intersects(zenoh.KeyExpr(key))


def test_alive_keys_round_trip_and_match_their_wildcard():
    key = keys.alive_key("bebop1", "tracker")
    assert key == "helipad/bebop1/alive/tracker"
    assert keys.parse_alive_key(key) == ("bebop1", "tracker")
    assert zenoh.KeyExpr(keys.alive_wildcard("bebop1")).includes(zenoh.KeyExpr(key))
    assert zenoh.KeyExpr(keys.vehicle_wildcard("bebop1")).includes(zenoh.KeyExpr(key))


def test_liveliness_keys_are_not_data_keys():
    with pytest.raises(ValueError):
        keys.spec_for_key_expr(keys.alive_key("bebop1", "ibvs"))


@pytest.mark.parametrize(
    "vehicle", ["", "a/b", "*", "**", "$x", "a*", "a b", "bebop1\n", "a?", "#", ".", "x" * 65, 3]
)
def test_bad_vehicle_names_are_rejected(vehicle):
    with pytest.raises(ValueError, match="vehicle"):
        keys.key_expr("camera/image", vehicle)
    with pytest.raises(ValueError, match="vehicle"):
        keys.alive_key(vehicle, "tracker")
    with pytest.raises(ValueError, match="vehicle"):
        keys.vehicle_wildcard(vehicle)


@pytest.mark.parametrize("service", ["", "a/b", "*", "$s"])
def test_bad_service_names_are_rejected(service):
    with pytest.raises(ValueError, match="service"):
        keys.alive_key("bebop1", service)


@pytest.mark.parametrize("name", ["camera", "camera/image/", "cmd", "nope", "", None])
def test_unknown_key_names_are_rejected(name):
    with pytest.raises(ValueError, match="name"):
        keys.spec_for(name)


@pytest.mark.parametrize(
    "key",
    [
        "helipad/bebop1",
        "helipad/bebop1/nope",
        "other/bebop1/camera/image",
        "helipad/*/camera/image",
        "helipad//camera/image",
        "helipad/bebop1/camera/image/extra",
        "",
        None,
    ],
)
def test_malformed_full_keys_are_rejected(key):
    with pytest.raises(ValueError):
        keys.spec_for_key_expr(key)


def test_raw_frames_stay_on_board_and_search_and_detection_cross():
    crossing = {spec.name for spec in keys.KEYS if spec.crosses_link}
    assert {"camera/search", "detection"} <= crossing
    assert not {"camera/image", "camera/video", "cmd/velocity", "sim/truth"} & crossing


def test_rates_are_non_negative_and_streams_have_a_rate():
    for spec in keys.KEYS:
        assert spec.rate_hz >= 0.0
        assert spec.description
    assert keys.spec_for("camera/image").rate_hz == 30.0
    assert all(keys.spec_for(n).rate_hz == 0.0 for n in OPERATOR_KEYS)


OPERATOR_KEYS = ("cmd/land", "cmd/takeoff", "cmd/hover", "cmd/resume", "cmd/emergency")


def test_operator_commands_and_the_bridge_status_cross_the_link_and_are_recorded():
    # A ground station must be able to stop the drone and see that it did.
    for name in (*OPERATOR_KEYS, "bridge/status"):
        spec = keys.spec_for(name)
        assert spec.crosses_link and spec.recorded, name
    assert keys.spec_for("bridge/status").rate_hz == 1.0
