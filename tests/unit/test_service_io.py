"""The service table and the shared runner that reads it."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
import pytest

from helipad.camera import BEBOP2
from schemas import Altitude, CameraInfo, Track, VehicleState
from schemas.io import (
    ALL_KEYS,
    GROUND,
    SERVICES,
    Input,
    ServiceIO,
    consumers_of,
    published_by,
    service_io,
)
from schemas.keys import KEYS
from schemas.link import link_role
from schemas.messages import corners_from_array
from services.common.runner import Inputs, serve
from services.common.testing import FakeNode

_SERVICE_CLASSES = {
    "bebop_bridge": "services.bebop_bridge.service:Bridge",
    "tracker": "services.tracker.service:TrackerService",
    "detector": "services.detector.service:DetectorService",
    "ibvs": "services.ibvs.service:IbvsService",
    "recorder": "services.recorder.service:RecorderService",
    "viz": "services.viz.service:VizService",
}


def _cls(path: str) -> Any:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def test_every_service_has_one_row_and_its_module_exists() -> None:
    names = [row.name for row in SERVICES]
    assert len(set(names)) == len(names)
    assert set(names) == {"bebop_bridge", "tracker", "detector", "ibvs", "recorder", "viz"}
    for row in SERVICES:
        importlib.import_module(row.module)


def test_handler_names_follow_the_key_names() -> None:
    assert Input("camera/image").handler == "on_camera_image"
    assert Input("cmd/velocity").handler == "on_cmd_velocity"
    assert Input(ALL_KEYS).handler == "on_sample"


@pytest.mark.parametrize("service", sorted(_SERVICE_CLASSES))
def test_each_service_class_has_a_handler_for_every_input_of_its_row(service: str) -> None:
    cls = _cls(_SERVICE_CLASSES[service])
    assert cls.IO is service_io(service)
    for row in service_io(service).inputs:
        assert callable(getattr(cls, row.handler, None)), f"{cls.__name__}.{row.handler}"


def test_every_published_key_has_exactly_one_publisher_among_the_services() -> None:
    # Operator commands come from the command line tool, not from a service.
    operator = {"cmd/takeoff", "cmd/hover", "cmd/resume", "cmd/emergency"}
    for spec in KEYS:
        publishers = [row.name for row in SERVICES if spec.name in row.outputs]
        if spec.name in operator:
            assert publishers == [], spec.name
        else:
            assert len(publishers) == 1, (spec.name, publishers)


def test_what_the_stepping_services_publish_and_who_reads_it() -> None:
    assert published_by("tracker", "detector", "ibvs") == (
        "track",
        "camera/search",
        "detection",
        "cmd/velocity",
        "ibvs/status",
        "cmd/land",
    )
    assert service_io("ibvs").triggers == ("altitude", "track")
    assert service_io("bebop_bridge").triggers == ()
    assert set(consumers_of("track")) == {"ibvs", "bebop_bridge", "recorder", "viz"}


def test_bad_rows_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="unknown key"):
        Input("camera/imagee")
    with pytest.raises(ValueError, match="listed twice"):
        ServiceIO("x", "m", (Input("track"), Input("track")), (), "air")
    with pytest.raises(ValueError, match="side must be"):
        ServiceIO("x", "m", (), (), "sea")
    with pytest.raises(ValueError, match="unknown 'nope'"):
        service_io("nope")


class _Recorder:
    """Records which handler saw which message, in the order the runner calls them."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, int]] = []

    def on_camera_info(self, msg: CameraInfo) -> None:
        self.calls.append(("camera/info", msg.stamp_ns))

    def on_state(self, msg: VehicleState) -> None:
        self.calls.append(("state", msg.stamp_ns))

    def on_altitude(self, msg: Altitude) -> None:
        self.calls.append(("altitude", msg.stamp_ns))

    def on_track(self, msg: Track) -> None:
        self.calls.append(("track", msg.stamp_ns))
        if msg.seq == 13:
            raise ValueError("unlucky")
        if msg.seq == 666:
            raise ZeroDivisionError("a bug")


def _track(seq: int, stamp_ns: int) -> Track:
    return Track(
        stamp_ns, seq, "lost", "", (0.0, 0.0, 0.0, 0.0), corners_from_array(np.zeros((12, 2))), -1
    )


def test_the_runner_hands_what_is_pending_over_in_table_order() -> None:
    node = FakeNode("ibvs")
    service = _Recorder()
    inputs = Inputs(node, service, service_io("ibvs"))
    # Arrival order: track, altitude, state, info; the table puts state before the track.
    # (The in-memory node delivers what it publishes to its own subscribers, as Zenoh does.)
    for key, msg in [
        ("track", _track(1, 4)),
        ("altitude", Altitude(3, 1, 2.0, "sim")),
        ("state", VehicleState(2, "flying", 90.0, "sim", True)),
        ("camera/info", CameraInfo.from_intrinsics(BEBOP2, 1, "sim")),
    ]:
        node.publisher(key).put(msg)
    assert inputs.handle_pending() == 4
    assert service.calls == [("camera/info", 1), ("state", 2), ("altitude", 3), ("track", 4)]


def test_serve_announces_once_subscribed_and_contains_handler_errors() -> None:
    node = FakeNode("ibvs")
    service = _Recorder()
    node.feed("track", _track(13, 1)).feed("track", _track(666, 2)).feed("track", _track(3, 3))
    assert not node.announced
    serve(node, service, service_io("ibvs"))
    assert node.announced
    assert [c for c in service.calls if c[0] == "track"] == [
        ("track", 1),
        ("track", 2),
        ("track", 3),
    ]
    assert node.library_errors == 1  # the ValueError is a warning, the bug is counted


def test_serve_subscribes_only_the_inputs_the_service_asks_for() -> None:
    class OnlyTracks(_Recorder):
        def inputs(self) -> tuple[str, ...]:
            return ("track",)

    node = FakeNode("ibvs")
    service = OnlyTracks()
    node.feed("altitude", Altitude(1, 1, 2.0, "sim")).feed("track", _track(1, 2))
    serve(node, service, service_io("ibvs"))
    assert service.calls == [("track", 2)]

    class Stray(_Recorder):
        def inputs(self) -> tuple[str, ...]:
            return ("detection",)

    with pytest.raises(ValueError, match="not in its table row"):
        Inputs(FakeNode("ibvs"), Stray(), service_io("ibvs"))


def test_a_missing_handler_is_a_clear_error() -> None:
    with pytest.raises(TypeError, match="no on_detection"):
        Inputs(FakeNode("tracker"), _Recorder(), service_io("tracker"))


def test_tick_runs_every_round_and_sets_the_wait() -> None:
    class Ticking(_Recorder):
        def __init__(self) -> None:
            super().__init__()
            self.ticks: list[float] = []

        def tick(self, now_s: float) -> float:
            self.ticks.append(now_s)
            return 0.1

    node = FakeNode("ibvs")
    node.advance(0.35)
    service = Ticking()
    serve(node, service, service_io("ibvs"))
    # The wait ends every 0.1 s of scripted time: ticks at 0, 0.1, 0.2, 0.3 (then 0.35, stop).
    assert [round(t, 3) for t in service.ticks[:4]] == [0.0, 0.1, 0.2, 0.3]


def _split_flows(*, defaults_only: bool) -> dict[tuple[str, str], set[str]]:
    """Keys a landing service on one side publishes that a service on the other reads."""
    flows: dict[tuple[str, str], set[str]] = {("air", "ground"): set(), ("ground", "air"): set()}
    for producer in SERVICES:
        for consumer in SERVICES:
            if producer.side == consumer.side or not consumer.outputs:
                continue  # the recorder and the live view take whatever crosses
            wanted = {i.name for i in consumer.inputs if not (defaults_only and i.setting)}
            flows[(producer.side, consumer.side)] |= wanted & set(producer.outputs)
    return flows


def test_the_link_rules_let_through_what_the_split_services_exchange() -> None:
    flows = _split_flows(defaults_only=True)
    assert flows == {("ground", "air"): {"detection"}, ("air", "ground"): {"camera/search"}}
    every = _split_flows(defaults_only=False)
    # Raw frames stay on board: a detector reading them (source=image) runs unsplit.
    assert every[("air", "ground")] - flows[("air", "ground")] == {
        "camera/image",
        "camera/info",
        "altitude",
    }
    assert service_io("detector").input("camera/image").setting
    for key in every[("ground", "air")]:
        assert key in link_role("ground").sends and key in link_role("air").receives, key
    for key in every[("air", "ground")] - {"camera/image"}:
        assert key in link_role("air").sends and key in link_role("ground").receives, key
    # And the ground side may send nothing that no ground service publishes.
    ground_outputs = {k for r in SERVICES if r.side == GROUND for k in r.outputs}
    assert set(link_role("ground").sends) <= ground_outputs


def test_the_launcher_takes_modules_and_sides_from_the_table() -> None:
    from services.launch import AIR_SERVICES, GROUND_SERVICES, RunOptions, is_ground, service_specs

    specs = service_specs(RunOptions(record="run.mcap", viz_port=0))
    assert [s.name for s in specs] == [
        "recorder",
        "bebop_bridge",
        "tracker",
        "detector",
        "ibvs",
        "viz",
    ]
    for spec in specs:
        assert spec.module == service_io(spec.name).module
        assert is_ground(spec) == (service_io(spec.name).side == GROUND)
    assert AIR_SERVICES == ("bebop_bridge", "tracker", "ibvs")
    assert GROUND_SERVICES == ("detector",)


def test_serve_starts_before_announcing_and_closes_even_when_a_tick_fails() -> None:
    class Lifecycle(_Recorder):
        def __init__(self, node: FakeNode) -> None:
            super().__init__()
            self.node = node
            self.events: list[tuple[str, bool]] = []

        def start(self) -> None:
            self.events.append(("start", self.node.announced))

        def tick(self, now_s: float) -> float:
            self.events.append(("tick", self.node.announced))
            raise RuntimeError("the backend went away")

        def close(self) -> None:
            self.events.append(("close", self.node.announced))

    node = FakeNode("ibvs")
    service = Lifecycle(node)
    with pytest.raises(RuntimeError, match="went away"):
        serve(node, service, service_io("ibvs"))
    assert service.events == [("start", False), ("tick", True), ("close", True)]


def test_the_table_prints_one_service_with_its_inputs_in_order_and_outputs() -> None:
    from schemas.io import table_text

    text = table_text()
    assert text.count(" in: ") == len(SERVICES) and text.count(" out: ") == len(SERVICES)
    ibvs = "ibvs         air    in: camera/info(latest), state(16), altitude(32)*, track(4)*"
    assert ibvs in text
    assert "recorder     ground in: **(unbounded) +tick" in text
