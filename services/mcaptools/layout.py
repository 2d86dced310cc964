"""The Foxglove layout of the viewing channels, and its check against a recording.

:func:`layout` builds, with foxglove-sdk's typed layout model, the layout kept in
``config/foxglove-layout.json``: the camera with the detection and track overlays;
plots of the IBVS error norm, the height (altitude, the IBVS depth and, simulated,
the true height) and the velocity commands; the landing phase, track status and
flying state over time; the state lines; a 3D view of the simulated pose.

:func:`check_layout` reads every topic and message path a layout names and checks
it against a recording: the topic is a channel with the schema the panel needs, each
field of the path is a field of that schema, and the path gives values of the kind
the panel shows (numbers for a plot) on the recorded messages. ``python -m
services.mcaptools.layout`` prints the layout (``--vehicle``) or checks one
(``--check RUN.mcap``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from mcap.records import Channel, Message, Schema

from schemas import keys
from services.mcaptools import foxglove, views
from services.mcaptools.protodecode import Descriptors
from services.mcaptools.recover import ScanState, scan
from services.mcaptools.viewread import ViewFormatError, ViewReader

_CONFIG = os.path.join(os.path.dirname(__file__), "..", "..", "config")
#: Where the repository keeps the layouts (for the default vehicle), by camera channel:
#: ``jpeg`` the JPEG viewing frames (sim recordings, the live view), ``video`` the
#: drone's own H.264 (recordings of the bebop backend, ``services/mcaptools/video.py``).
LAYOUT_PATHS = {
    "jpeg": os.path.join(_CONFIG, "foxglove-layout.json"),
    "video": os.path.join(_CONFIG, "foxglove-layout-video.json"),
}
LAYOUT_PATH = LAYOUT_PATHS["jpeg"]
#: The schemas Foxglove's Image panel shows.
IMAGE_SCHEMAS = ("foxglove.CompressedImage", "foxglove.CompressedVideo")

#: Recorded messages per topic a path is evaluated on (enough to meet every phase).
MAX_MESSAGES_PER_TOPIC = 5000


def _joint(topic: str, name: str) -> str:
    return f'{topic}.joints[:]{{name=="{name}"}}.position'


def layout(vehicle: str = keys.DEFAULT_VEHICLE, camera: str = "jpeg") -> Any:
    """The ``foxglove.layouts.Layout`` of ``vehicle``'s viewing channels, the camera
    panel on the JPEG viewing frames (``jpeg``: sim runs, the live view) or on the
    drone's H.264 (``video``: bebop recordings, which have no simulated pose)."""
    import foxglove.layouts as fl

    if camera not in LAYOUT_PATHS:
        raise ValueError(f"camera must be one of {sorted(LAYOUT_PATHS)}, got {camera!r}")
    # A real drone's recording (its H.264) has no simulated pose: no 3D view, no true z.
    flown = camera == "video"
    image_topic = (
        keys.key_expr("camera/video", vehicle) if flown else views.view_topic(vehicle, "camera")
    )

    def topic(suffix: str) -> str:
        return views.view_topic(vehicle, suffix)

    def plot(title: str, series: list[tuple[str, str]], y_label: str) -> Any:
        paths = [fl.PlotSeries(value=value, label=label) for label, value in series]
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, y_axis_label=y_label))

    status, command = topic("plot/ibvs_status"), topic("plot/cmd_velocity")
    image = fl.ImagePanel(
        title="camera, detection and track",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=image_topic,
                annotations={
                    topic("detection"): fl.ImageAnnotationSettings(visible=True),
                    topic("track"): fl.ImageAnnotationSettings(visible=True),
                },
            )
        ),
    )
    states = fl.StateTransitionsPanel(
        title="phase, track and flying state",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value=f"{topic('phase')}.message", label="phase"),
                fl.StateTransitionsSeries(value=f"{topic('track')}.texts[0].text", label="track"),
                fl.StateTransitionsSeries(value=f"{topic('state')}.message", label="flying"),
            ]
        ),
    )
    error = plot("IBVS error norm", [("error norm", _joint(status, "error_norm"))], "||e||")
    heights = [
        ("altitude", _joint(topic("plot/altitude"), "z_m")),
        ("IBVS depth Z", _joint(status, "z_m")),
    ]
    if not flown:
        heights.append(("sim truth z", f"{topic('pose')}.translation.z"))
    height = plot("height", heights, "m")
    velocity = plot(
        "velocity commands (body FLU)",
        [
            ("vx forward", _joint(command, "vx_mps")),
            ("vy left", _joint(command, "vy_mps")),
            ("vz up", _joint(command, "vz_mps")),
            ("yaw rate [rad/s]", _joint(command, "yaw_rate_radps")),
        ],
        "m/s",
    )
    log = fl.LogPanel(title="state", config=fl.LogConfig(topic_to_render=topic("state")))
    scene = fl.ThreeDeePanel(
        title="pose (simulation)", config=fl.ThreeDeeConfig(follow_tf=foxglove.WORLD_FRAME)
    )

    def column(*items: tuple[float, Any]) -> Any:
        return fl.SplitContainer(
            direction="column",
            items=[fl.SplitItem(proportion=p, content=c) for p, c in items],
        )

    left = column((3, image), (1, states), (1, log))
    plots: list[tuple[float, Any]] = [(1, error), (1, height), (1, velocity)]
    right = column(*plots) if flown else column(*plots, (1, scene))
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=left),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def layout_json(vehicle: str = keys.DEFAULT_VEHICLE, camera: str = "jpeg") -> str:
    """The layout as the indented JSON kept in the repository."""
    return json.dumps(json.loads(layout(vehicle, camera).to_json()), indent=2) + "\n"


# -- the check ------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """One thing a panel names: a topic (``path`` empty) or a message path on it."""

    panel: str
    topic: str
    path: str
    schema: tuple[str, ...] | None  # the schemas the panel shows, None: any
    numeric: bool = False


def references(content: dict[str, Any]) -> Iterator[Reference]:
    """Every topic and message path of a layout's ``content``; ValueError on a panel
    type the check does not know (so a new panel cannot go unchecked)."""
    if content.get("type") == "split":
        for item in content.get("items", []):
            yield from references(item["content"])
        return
    if content.get("type") != "panel":
        raise ValueError(f"layout: unknown content type {content.get('type')!r}")
    kind, config = content.get("panelType"), content.get("config") or {}
    title = str(content.get("title") or kind)
    if kind == "Image":
        mode = config.get("imageMode", {})
        yield Reference(title, mode.get("imageTopic", ""), "", IMAGE_SCHEMAS)
        for annotated in mode.get("annotations", {}):
            yield Reference(title, annotated, "", ("foxglove.ImageAnnotations",))
    elif kind in ("Plot", "StateTransitions"):
        for series in config.get("paths", []):
            topic, path = split_path(series.get("value", ""))
            yield Reference(title, topic, path, None, numeric=kind == "Plot")
    elif kind == "Log":
        yield Reference(title, config.get("topicToRender", ""), "", ("foxglove.Log",))
    elif kind == "ThreeDee":
        frame = config.get("followTf")
        if frame:
            yield Reference(title, "", f"frame {frame}", ("foxglove.FrameTransform",))
    else:
        raise ValueError(f"layout: panel type {kind!r} is not one the check knows")


_SEGMENT = re.compile(
    r"""\.(?P<field>[A-Za-z_][A-Za-z0-9_]*)
      | \[(?P<index>-?\d+)\]
      | \[(?P<slice>:)\]
      | \{(?P<key>[A-Za-z_][A-Za-z0-9_]*)==(?P<value>"[^"]*"|-?[0-9.]+)\}""",
    re.VERBOSE,
)


def split_path(message_path: str) -> tuple[str, str]:
    """``(topic, rest)`` of a Foxglove message path (topics here have no dot)."""
    topic, dot, rest = message_path.partition(".")
    return topic, dot + rest


def _segments(path: str) -> list[re.Match[str]]:
    out, pos = [], 0
    while pos < len(path):
        match = _SEGMENT.match(path, pos)
        if match is None:
            raise ValueError(f"cannot read the message path from {path[pos:]!r}")
        out.append(match)
        pos = match.end()
    return out


def _schema_problem(descriptors: Descriptors, type_name: str, path: str) -> str | None:
    """Why ``path`` is not a path of fields of ``type_name`` (None: it is)."""
    current: str | None = type_name
    repeated = False
    for seg in _segments(path):
        if seg["index"] is not None or seg["slice"] is not None:
            if not repeated:
                return f"{seg[0]} indexes a field that is not a list"
            repeated = False
            continue
        if seg["key"] is not None:
            if current is None or seg["key"] not in descriptors.fields(current):
                return f"filter field {seg['key']!r} is not a field of {current}"
            continue
        if current is None or repeated:
            return f".{seg['field']} is read from a value that has no fields"
        fields = descriptors.fields(current)
        if seg["field"] not in fields:
            return f"{seg['field']!r} is not a field of {current} (fields: {sorted(fields)})"
        f = fields[seg["field"]]
        current, repeated = (f.type_name if f.is_message else None), f.repeated
    return None


def evaluate(message: Any, path: str) -> list[Any]:
    """The values ``path`` gives on one decoded message (a list: slices fan out)."""
    values = [message]
    for seg in _segments(path):
        nxt: list[Any] = []
        for v in values:
            if seg["field"] is not None and isinstance(v, dict) and seg["field"] in v:
                nxt.append(v[seg["field"]])
            elif seg["index"] is not None and isinstance(v, list):
                i = int(seg["index"])
                if -len(v) <= i < len(v):
                    nxt.append(v[i])
            elif seg["slice"] is not None and isinstance(v, list):
                nxt.extend(v)
            elif seg["key"] is not None and isinstance(v, dict):
                want = seg["value"]
                wanted = want[1:-1] if want.startswith('"') else float(want)
                if v.get(seg["key"]) == wanted:
                    nxt.append(v)
        values = nxt
    return values


def check_layout(content: dict[str, Any], recording: str | os.PathLike[str]) -> list[str]:
    """What in a layout does not match ``recording``'s viewing channels (empty: all does).

    ``content`` is the layout's ``content`` object (as in its JSON file).
    """
    refs = list(references(content))
    topics = {r.topic for r in refs if r.topic}
    channels, messages, frames = _read(recording, topics)
    problems = []
    for ref in refs:
        where = f"{ref.panel}: {ref.topic}{ref.path}"
        if not ref.topic:  # a frame the 3D panel follows
            frame = ref.path.removeprefix("frame ")
            if frame not in frames:
                problems.append(f"{where}: no FrameTransform names frame {frame!r}")
            continue
        found = channels.get(ref.topic)
        if found is None:
            problems.append(f"{where}: no such channel in the recording")
            continue
        channel, schema = found
        if ref.schema is not None and (schema is None or schema.name not in ref.schema):
            problems.append(
                f"{where}: schema is {schema and schema.name}, the panel needs "
                + " or ".join(ref.schema)
            )
            continue
        if not messages[ref.topic]:
            problems.append(f"{where}: the channel has no readable message")
            continue
        if not ref.path:
            continue
        problem = _path_problem(ref, channel, schema, messages[ref.topic])
        if problem:
            problems.append(f"{where}: {problem}")
    return problems


def _path_problem(
    ref: Reference, channel: Channel, schema: Schema | None, decoded: list[dict[str, Any]]
) -> str | None:
    try:
        if channel.message_encoding == "protobuf" and schema is not None:
            why = _schema_problem(ViewReader().descriptors(schema), schema.name, ref.path)
            if why:
                return why
        values = [v for m in decoded for v in evaluate(m, ref.path)]
    except (ValueError, ViewFormatError) as exc:
        return str(exc)
    if not values:
        return f"gives no value on any of {len(decoded)} recorded messages"
    if ref.numeric and not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in values
    ):
        return "gives values that are not numbers"
    if not ref.numeric and not all(isinstance(v, str | int | float) for v in values):
        return "gives values that are not scalars"
    return None


def _read(
    recording: str | os.PathLike[str], topics: set[str]
) -> tuple[dict[str, tuple[Channel, Schema | None]], dict[str, list[dict[str, Any]]], set[str]]:
    state = ScanState(os.fspath(recording))
    reader = ViewReader()
    by_id: dict[int, tuple[Channel, Schema | None]] = {}
    channels: dict[str, tuple[Channel, Schema | None]] = {}
    messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
    frames: set[str] = set()
    for record in scan(recording, state):
        if isinstance(record, Channel) and record.metadata.get("kind") in ("view", "video"):
            found = (record, state.schemas.get(record.schema_id))
            by_id[record.id] = channels[record.topic] = found
        elif isinstance(record, Message) and record.channel_id in by_id:
            channel, schema = by_id[record.channel_id]
            wanted = channel.topic in topics
            is_tf = schema is not None and schema.name == "foxglove.FrameTransform"
            if not (wanted or is_tf) or len(messages[channel.topic]) >= MAX_MESSAGES_PER_TOPIC:
                continue
            try:
                decoded = reader.decode(channel, schema, record.data)
            except ViewFormatError:
                continue  # the channel then has fewer (or no) readable messages: reported
            if is_tf:
                frames.update(
                    str(decoded.get(k, "")) for k in ("parent_frame_id", "child_frame_id")
                )
            if wanted:
                messages[channel.topic].append(decoded)
    return channels, messages, frames


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.mcaptools.layout",
        description="Print the Foxglove layout of the viewing channels, or check one.",
    )
    parser.add_argument("--vehicle", default=keys.DEFAULT_VEHICLE)
    parser.add_argument(
        "--camera",
        choices=sorted(LAYOUT_PATHS),
        default="jpeg",
        help="the camera panel's channel: JPEG viewing frames, or the drone's H.264",
    )
    parser.add_argument("--check", metavar="RUN.mcap", help="check LAYOUT against a recording")
    parser.add_argument("--layout", default=None, help="the layout file --check reads")
    args = parser.parse_args(argv)
    if not args.check:
        sys.stdout.write(layout_json(args.vehicle, args.camera))
        return 0
    try:
        with open(args.layout or LAYOUT_PATHS[args.camera], encoding="utf-8") as f:
            content = json.load(f)["content"]
        problems = check_layout(content, args.check)
    except (OSError, ValueError, KeyError) as exc:
        print(f"layout check: {exc}", file=sys.stderr)
        return 2
    for problem in problems:
        print(problem)
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
