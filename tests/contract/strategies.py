"""Hypothesis strategies and fixed examples for every wire message.

Strategies are derived from the field specs the messages declare, so a new
field is covered without editing this file; the two types with cross-field
rules (image size, JPEG marker) get their own builders.
"""

from __future__ import annotations

from typing import Any, TypeVar, cast

import cv2
import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from schemas import MESSAGE_TYPES, CameraImage, SearchFrame
from schemas.fields import (
    BoolSpec,
    BytesSpec,
    EnumSpec,
    FieldSpec,
    FloatSpec,
    IntSpec,
    MatSpec,
    StrSpec,
    VecSpec,
)
from schemas.messages import CameraVideo, Message

M = TypeVar("M", bound=Message)

#: Fixed-seed, database-free settings so every run checks the same cases.
FIXED = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_finite = st.floats(allow_nan=False, allow_infinity=False)


def value_strategy(spec: FieldSpec) -> st.SearchStrategy[Any]:
    """Values a field of this spec accepts."""
    if isinstance(spec, IntSpec):
        return st.integers(spec.ge, spec.le)
    if isinstance(spec, FloatSpec):
        lo = None if spec.ge == -np.inf else spec.ge
        hi = None if spec.le == np.inf else spec.le
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    if isinstance(spec, BoolSpec):
        return st.booleans()
    if isinstance(spec, EnumSpec):
        return st.sampled_from(spec.values)
    if isinstance(spec, StrSpec):
        return st.text(max_size=spec.max_len)
    if isinstance(spec, BytesSpec):
        return st.binary(max_size=64)
    if isinstance(spec, VecSpec):
        return st.tuples(*[_finite] * spec.length)
    if isinstance(spec, MatSpec):
        return st.tuples(*[st.tuples(*[_finite] * spec.cols)] * spec.rows)
    raise AssertionError(f"no strategy for {spec!r}")


@st.composite
def _camera_images(draw: st.DrawFn) -> CameraImage:
    w = draw(st.integers(1, 24))
    h = draw(st.integers(1, 24))
    encoding = draw(st.sampled_from(("mono8", "bgr8")))
    n = w * h * (3 if encoding == "bgr8" else 1)
    data = draw(st.binary(min_size=n, max_size=n))
    return CameraImage(
        draw(st.integers(0, 2**63 - 1)), draw(st.integers(0, 2**40)), w, h, encoding, data
    )


@st.composite
def _search_frames(draw: st.DrawFn) -> SearchFrame:
    tail = draw(st.binary(max_size=200))
    w, h, sw, sh = (draw(st.integers(1, 8192)) for _ in range(4))
    return SearchFrame(
        draw(st.integers(0, 2**63 - 1)),
        draw(st.integers(0, 2**40)),
        w,
        h,
        sw,
        sh,
        "jpeg",
        b"\xff\xd8" + tail,
    )


@st.composite
def _camera_videos(draw: st.DrawFn) -> CameraVideo:
    start = draw(st.sampled_from((b"\x00\x00\x01", b"\x00\x00\x00\x01")))
    return CameraVideo(
        draw(st.integers(0, 2**63 - 1)),
        draw(st.integers(0, 2**40)),
        "h264",
        draw(st.booleans()),
        draw(st.sampled_from(("mono8", "bgr8"))),
        start + draw(st.binary(max_size=200)),
    )


def message_strategy(msg_type: type[Message]) -> st.SearchStrategy[Message]:
    """Valid messages of one type."""
    if msg_type is CameraImage:
        return _camera_images()
    if msg_type is CameraVideo:
        return _camera_videos()
    if msg_type is SearchFrame:
        return _search_frames()
    return st.builds(
        msg_type, **{name: value_strategy(spec) for name, spec in msg_type.field_specs()}
    )


def any_message() -> st.SearchStrategy[Message]:
    return st.one_of(*[message_strategy(t) for t in MESSAGE_TYPES])


def real_jpeg(width_px: int = 214, height_px: int = 120) -> bytes:
    """A real JPEG of a white ring and bar on grey, as the tracker would send."""
    img = np.full((height_px, width_px), 60, np.uint8)
    c = (width_px // 2, height_px // 2)
    cv2.circle(img, c, height_px // 3, 255, 4)
    cv2.rectangle(img, (c[0] - 10, c[1] - 3), (c[0] + 10, c[1] + 3), 255, -1)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    return buf.tobytes()


def example(msg_type: type[M]) -> M:
    """One deterministic, realistic valid message of each type."""
    from schemas import (
        Altitude,
        BridgeStatus,
        CameraInfo,
        Detection,
        EmergencyCommand,
        HoverCommand,
        IbvsStatus,
        LandCommand,
        ResumeCommand,
        SimTruth,
        TakeoffCommand,
        Track,
        VehicleState,
        VelocityCommand,
    )

    stamp, seq = 1_700_000_000_123_456_789, 4242
    rng = np.random.default_rng(7)
    corners = tuple((float(u), float(v)) for u, v in rng.uniform(300, 500, (12, 2)))
    examples: dict[type[Message], Message] = {
        CameraImage: CameraImage.from_array(rng.integers(0, 256, (48, 64), np.uint8), stamp, seq),
        CameraVideo: CameraVideo(
            stamp, seq, "h264", True, "mono8", b"\x00\x00\x00\x01\x65\x88\x84\x00\x33"
        ),
        CameraInfo: CameraInfo(
            stamp, 856, 480, 537.292878, 527.000348, 427.331854, 240.226888, "bebop2"
        ),
        SearchFrame: SearchFrame(stamp, seq, 214, 120, 856, 480, "jpeg", real_jpeg()),
        Altitude: Altitude(stamp, 17, 2.5, "fused"),
        VehicleState: VehicleState(stamp, "hovering", 87.0, "sim", True),
        Detection: Detection(
            stamp, seq, True, (427.0, 240.0), 80.5, corners, 0.01, 0.02, 0.31, False, 12.5
        ),
        Track: Track(stamp, seq, "tracking", "", (350.0, 160.0, 160.0, 160.0), corners, 4200),
        IbvsStatus: IbvsStatus(
            stamp,
            seq,
            "servoing",
            0.42,
            "l2_norm_normalised_xy",
            0.1,
            -0.05,
            -0.2,
            0.01,
            0.5,
            2.5,
            seq - 3,
        ),
        VelocityCommand: VelocityCommand(stamp, seq, 0.1, -0.05, -0.2, 0.01),
        LandCommand: LandCommand(stamp, "error below threshold"),
        TakeoffCommand: TakeoffCommand(stamp, "operator"),
        HoverCommand: HoverCommand(stamp, "track lost"),
        ResumeCommand: ResumeCommand(stamp, "operator: area clear"),
        EmergencyCommand: EmergencyCommand(stamp, "operator: person under the drone"),
        BridgeStatus: BridgeStatus(
            stamp,
            "sim",
            True,
            "flying",
            "hover_operator",
            "operator hover hold",
            6.5,
            11.25,
            17.0,
            812,
            8.75,
            10.5,
            930,
            2,
            812,
            3,
            5,
            41,
            1,
            0,
            0,
            "hover",
            stamp - 1_000,
            True,
        ),
        SimTruth: SimTruth(
            stamp, seq, 0.5, -0.2, 3.0, 0.0, 0.01, 0.3, 0.1, 0.0, -0.1, 0.0, 0.0, 0.5
        ),
    }
    return cast(M, examples[msg_type])
