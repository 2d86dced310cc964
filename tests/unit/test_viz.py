"""The live view: the recorder's viewing messages, rate-limited camera, bad input counted."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from schemas import Altitude, CameraImage, Track
from schemas.io import service_io
from services.common.runner import ServiceStartError, serve
from services.common.testing import FakeNode
from services.mcaptools import foxglove, views
from services.mcaptools.protodecode import Descriptors
from services.viz.service import FoxgloveSink, LiveView, VizService, VizSettings
from tests.integration.conftest import sample_messages

pytest.importorskip("foxglove", reason="the viz extra (foxglove-sdk) is part of make test")


class ListSink:
    """Decodes what it is handed from the protobuf schema a live channel advertises."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, str, dict, int]] = []

    def __call__(self, topic: str, schema_name: str, data: bytes, log_time_ns: int) -> None:
        schema = foxglove.schema_of(schema_name)
        assert schema.encoding == "protobuf"
        body = Descriptors(schema.data).decode(schema_name, data)
        self.messages.append((topic, schema_name, body, log_time_ns))

    def topics(self) -> set[str]:
        return {m[0] for m in self.messages}


def frame(stamp_ns: int, seq: int = 0) -> CameraImage:
    image = np.full((480, 856), 40, dtype=np.uint8)
    return CameraImage.from_array(image, stamp_ns, seq)


def test_every_viewed_key_gives_the_recorder_s_topic_and_a_valid_foxglove_message():
    sink = ListSink()
    live = LiveView("bebop1", sink, clock_ns=lambda: 42)
    samples = {type(m): m for m in sample_messages().values()}
    from schemas import keys

    for name in views.VIEWED_KEYS:
        assert live.show(name, samples[keys.spec_for(name).msg_type]), name
    assert sink.topics() == {
        "view/bebop1/camera",
        "view/bebop1/search",
        "view/bebop1/detection",
        "view/bebop1/track",
        "view/bebop1/plot/ibvs_status",
        "view/bebop1/plot/cmd_velocity",
        "view/bebop1/plot/altitude",
        "view/bebop1/plot/state",
        "view/bebop1/phase",
        "view/bebop1/state",
        "view/bebop1/pose",
    }
    for topic, schema_name, body, log_time in sink.messages:
        assert body, topic
        assert log_time == 42
        # what a live server advertises up front is exactly what is sent
        assert views.VIEW_SCHEMAS[topic.removeprefix("view/bebop1/")] == schema_name
    assert {t.removeprefix("view/bebop1/") for t in sink.topics()} == set(views.VIEW_SCHEMAS)


def test_the_server_advertises_every_channel_before_any_message():
    import asyncio

    websockets = pytest.importorskip("websockets")
    sink = FoxgloveSink("127.0.0.1", 0, "test")
    try:
        for suffix, schema_name in views.VIEW_SCHEMAS.items():
            sink.declare(views.view_topic("v", suffix), schema_name)

        async def advertised() -> set[str]:
            url = f"ws://127.0.0.1:{sink.port}"
            async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
                while True:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
                    if msg["op"] == "advertise":
                        return {ch["topic"] for ch in msg["channels"]}

        topics = asyncio.run(advertised())
    finally:
        sink.close()
    assert topics == {views.view_topic("v", suffix) for suffix in views.VIEW_SCHEMAS}


def test_the_camera_channel_is_rate_limited_by_message_time():
    sink = ListSink()
    live = LiveView("v", sink, camera_hz=10.0)
    shown = [live.show(views.CAMERA_KEY, frame(k * 33_333_333, k)) for k in range(30)]  # 1 s
    assert sum(shown) == 10 and shown[0]
    assert all(m[0] == "view/v/camera" for m in sink.messages)


def test_keys_without_a_view_and_messages_that_cannot_be_shown_send_nothing():
    sink = ListSink()
    live = LiveView("v", sink)
    assert not live.show("bridge/status", sample_messages()[type(Altitude(0, 0, 1.0, "sim"))])
    assert not live.show(views.TRACK_KEY, object())  # no fields: counted, not raised
    assert live.errors == 1 and sink.messages == []


def test_serve_shows_valid_messages_and_counts_garbage_without_stopping():
    node = FakeNode("viz", "bebop1")
    track = next(m for m in sample_messages().values() if isinstance(m, Track))
    node.feed("track", b"\x93garbage").feed("altitude", Altitude(1, 0, 1.5, "sim"))
    node.feed("track", track).advance(0.1)
    sink = ListSink()
    service = VizService(node, VizSettings(), sink)
    serve(node, service, VizService.IO)
    assert node.announced
    assert sink.topics() == {"view/bebop1/track", "view/bebop1/plot/altitude"}
    assert service.live.sent == 2
    assert node.counters()["track"].undecodable == 1


def test_the_view_subscribes_to_every_key_it_has_a_view_for():
    viewed = {
        views.CAMERA_KEY,
        views.SEARCH_KEY,
        views.DETECTION_KEY,
        views.TRACK_KEY,
        *views.PLOT_KEYS,
        views.STATE_KEY,
        views.TRUTH_KEY,
    }
    assert {i.name for i in service_io("viz").inputs} == viewed == set(views.VIEWED_KEYS)


@pytest.mark.parametrize(
    ("field", "value"),
    [("port", 70000), ("camera_hz", 0.0), ("jpeg_quality", 0), ("host", "")],
)
def test_bad_settings_are_rejected_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        VizSettings(**{field: value})


def test_a_port_in_use_is_a_clear_start_error():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ServiceStartError, match=f"cannot serve Foxglove on 127.0.0.1:{port}"):
            FoxgloveSink("127.0.0.1", port, "test")
