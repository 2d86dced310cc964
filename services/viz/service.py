"""The live view service: viewing messages of the newest samples, to a Foxglove sink.

Reads ``camera/image`` (newest frame only, JPEG-encoded at most ``camera_hz``) and
every other key that has a view (``views.VIEWED_KEYS``) of one vehicle, turns each
into the same viewing messages the recorder writes (``services.mcaptools.views``:
``view/<vehicle>/camera``, ``.../track``, ``.../plot/altitude``, ``.../phase``, ...;
protobuf with the Foxglove schemas) and logs them to a sink: the foxglove-sdk
WebSocket server, or any callable in tests. The layout in
``config/foxglove-layout.json`` fits the live view as it fits a recording.

A live view may drop (a slow viewer must never slow the landing): every
subscription but the plots keeps only the newest few messages (depths in its row of
``schemas.io``), and drops are counted in the status line like any service's.
Undecodable payloads are counted and skipped by the node; a message that cannot be
shown costs that message.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from schemas.io import service_io
from services.common.node import Node
from services.common.runner import ServiceStartError, run_service, serve
from services.common.settings import ServiceSettings
from services.mcaptools import foxglove, views

SERVICE = "viz"

log = logging.getLogger("helipad.viz")

#: A sink: ``(topic, schema name, protobuf bytes, log time ns)``.
Sink = Callable[[str, str, bytes, int], None]


@dataclass(frozen=True)
class VizSettings(ServiceSettings):
    """Live view settings (defaults < settings file < HELIPAD_* env < flags).

    Attributes
    ----------
    host : str
        Address the WebSocket server binds (``0.0.0.0`` to serve another machine).
    port : int
        Its port (Foxglove's default 8765; 0 picks a free one, logged).
    camera_hz : float
        Highest rate of the JPEG camera channel (encoding costs ~2 ms a frame).
    jpeg_quality : int
        Quality of that channel.
    """

    host: str = "127.0.0.1"
    port: int = 8765
    camera_hz: float = 10.0
    jpeg_quality: int = 70

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be in 0..65535, got {self.port}")
        if not self.camera_hz > 0:
            raise ValueError(f"camera_hz: must be > 0, got {self.camera_hz}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be in 1..100, got {self.jpeg_quality}")
        if not self.host:
            raise ValueError("host: must not be empty")


class LiveView:
    """Turns messages into viewing messages and hands them to a sink.

    Parameters
    ----------
    vehicle : str
        The ``<vehicle>`` of the viewing topics.
    sink : Sink
        Where the viewing messages go.
    camera_hz, jpeg_quality : float, int
        See ``VizSettings``.
    clock_ns : callable
        Log time of the messages (wall clock by default).
    """

    def __init__(
        self,
        vehicle: str,
        sink: Sink,
        *,
        camera_hz: float = 10.0,
        jpeg_quality: int = 70,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.vehicle, self.sink = vehicle, sink
        self.camera_period_ns = int(1e9 / camera_hz)
        self.jpeg_quality = jpeg_quality
        self.clock_ns = clock_ns
        self.sent = 0
        self.errors = 0
        self._camera_due_ns: int | None = None

    def show(self, name: str, msg: Any) -> bool:
        """Send the views of ``msg`` (arrived on key ``name``); True if any was sent."""
        try:
            shown = self._views(name, msg)
            encoded = [(v.suffix, v.schema_name, v.encode()) for v in shown]
        except (ValueError, TypeError, AttributeError) as exc:
            self.errors += 1
            log.debug("no viewing message for %s: %s", name, exc)
            return False
        for suffix, schema_name, data in encoded:
            self.sink(views.view_topic(self.vehicle, suffix), schema_name, data, self.clock_ns())
            self.sent += 1
        return bool(encoded)

    def _views(self, name: str, msg: Any) -> list[views.View]:
        if name != views.CAMERA_KEY:
            return views.light_views(name, msg, self.vehicle)
        # A schedule of due times one period apart (a frame within a tenth of a period of
        # its due time counts), restarted by a gap or a jump back (a replay restarting).
        period, due, stamp = self.camera_period_ns, self._camera_due_ns, msg.stamp_ns
        if due is not None and due - 2 * period <= stamp < due - period // 10:
            return []  # over the camera rate: this frame is not encoded
        base = due if due is not None and abs(stamp - due) < period else stamp
        self._camera_due_ns = base + period
        return [views.camera_view(msg, self.jpeg_quality)]


class FoxgloveSink:
    """The foxglove-sdk WebSocket server; one channel per viewing topic, made on first use.

    Raises
    ------
    ServiceStartError
        When foxglove-sdk is not installed or the port cannot be bound.
    """

    def __init__(self, host: str, port: int, name: str) -> None:
        try:
            import foxglove as fg  # the optional extra "viz"
        except ImportError as exc:
            raise ServiceStartError(
                "the live view needs foxglove-sdk: pip install -e '.[viz]'"
            ) from exc
        self._fg = fg
        try:
            self.server = fg.start_server(name=name, host=host, port=port)
        except RuntimeError as exc:  # FoxgloveError: e.g. the port is in use
            raise ServiceStartError(f"cannot serve Foxglove on {host}:{port}: {exc}") from exc
        self.port = int(self.server.port)
        self._channels: dict[str, Any] = {}

    def declare(self, topic: str, schema_name: str) -> Any:
        """The channel of ``topic``, made (and advertised to every client) on first use."""
        channel = self._channels.get(topic)
        if channel is None:
            schema = foxglove.schema_of(schema_name)
            channel = self._fg.Channel(topic, schema=schema, message_encoding=schema.encoding)
            self._channels[topic] = channel
        return channel

    def __call__(self, topic: str, schema_name: str, data: bytes, log_time_ns: int) -> None:
        self.declare(topic, schema_name).log(data, log_time=log_time_ns)

    def close(self) -> None:
        self.server.stop()


def _shows(name: str) -> Callable[[VizService, Any], None]:
    """The handler of key ``name``: show the message."""

    def handler(self: VizService, msg: Any) -> None:
        self._show(name, msg)

    handler.__name__ = "on_" + name.replace("/", "_")
    return handler


class VizService:
    """The live view on decoded messages: each ``on_<input>`` shows its message.

    ``sink`` is where the viewing messages go; by default the Foxglove WebSocket server
    of ``settings`` (started here, every channel declared before the first client, so
    Foxglove lists them all at once and no subscription races a channel being made).
    """

    IO = service_io(SERVICE)

    def __init__(self, node: Node, settings: VizSettings, sink: Sink | None = None) -> None:
        self.node = node
        self._server: FoxgloveSink | None = None
        if sink is None:
            self._server = FoxgloveSink(settings.host, settings.port, f"helipad {node.vehicle}")
            for suffix, schema_name in views.VIEW_SCHEMAS.items():
                self._server.declare(views.view_topic(node.vehicle, suffix), schema_name)
            log.info(
                "Foxglove live view on ws://%s:%d (Open connection in Foxglove)",
                settings.host,
                self._server.port,
            )
            sink = self._server
        self.live = LiveView(
            node.vehicle, sink, camera_hz=settings.camera_hz, jpeg_quality=settings.jpeg_quality
        )

    def _show(self, name: str, msg: Any) -> None:
        try:
            self.live.show(name, msg)
        except Exception:  # a bug met on one odd message must cost that message
            self.node.library_error(f"viewing {name}")

    on_camera_image = _shows(views.CAMERA_KEY)
    on_camera_search = _shows(views.SEARCH_KEY)
    on_detection = _shows(views.DETECTION_KEY)
    on_track = _shows(views.TRACK_KEY)
    on_ibvs_status = _shows(views.STATUS_KEY)
    on_cmd_velocity = _shows("cmd/velocity")
    on_altitude = _shows("altitude")
    on_state = _shows(views.STATE_KEY)
    on_sim_truth = _shows(views.TRUTH_KEY)

    def close(self) -> None:
        """Stop the server (if this service started it) and log what was shown."""
        log.info(
            "live view sent %d viewing messages (%d could not be shown)",
            self.live.sent,
            self.live.errors,
        )
        if self._server is not None:
            self._server.close()


def run(node: Node, settings: VizSettings) -> None:
    """The service logic: the live view under the shared runner, serving until stopped."""
    serve(node, VizService(node, settings), VizService.IO)


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(
        SERVICE,
        run,
        VizSettings,
        argv,
        description="Serve the viewing channels live to Foxglove (WebSocket).",
    )
