"""Camera-info YAML files in the ROS ``camera_info`` layout (``camera_calibration_parsers``).

::

    image_width: 856
    image_height: 480
    camera_name: bebop2
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob            # or equidistant (fisheye)
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx', 0, cx', 0, 0, fy', cy', 0, 0, 0, 1, 0]}

``load_camera_info`` turns one into a ``helipad.camera.CameraModel`` (and its name); any
way the file can be wrong is one ``CameraInfoError`` (a ``ValueError``) naming the file
and the field. ``write_camera_info`` writes one atomically (a temporary file renamed
over the target), so a reader never sees half a file.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

from helipad.camera import DISTORTION_MODELS, CameraIntrinsics, CameraModel

FIELDS = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
)
#: Largest image side accepted (the wire's ``MAX_SIDE_PX``).
MAX_SIDE_PX = 8192


class CameraInfoError(ValueError):
    """A camera-info file that cannot be turned into a camera model.

    Attributes
    ----------
    field : str
        The offending field (``"<file>"`` when the file as a whole is at fault).
    """

    def __init__(self, path: str, field: str, problem: str) -> None:
        where = path if field == "<file>" else f"{path}: {field}"
        super().__init__(f"camera info {where}: {problem}")
        self.field = field


def _matrix(data: dict[str, Any], name: str, rows: int, cols: int, path: str) -> list[float]:
    m = data[name]
    if not isinstance(m, dict) or set(m) != {"rows", "cols", "data"}:
        raise CameraInfoError(path, name, "must be a mapping of rows, cols and data")
    if m["rows"] != rows or m["cols"] != cols:
        raise CameraInfoError(path, name, f"must be {rows}x{cols}, got {m['rows']}x{m['cols']}")
    values = m["data"]
    if not isinstance(values, list) or len(values) != rows * cols:
        n = len(values) if isinstance(values, list) else type(values).__name__
        raise CameraInfoError(path, name, f"data must be a list of {rows * cols} numbers, got {n}")
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise CameraInfoError(path, f"{name}.data[{i}]", f"must be a finite number, got {v!r}")
        out.append(float(v))
    return out


def _pinhole(m: list[float], stride: int, name: str, path: str) -> tuple[float, ...]:
    """fx, fy, cx, cy of a row-major [[fx 0 cx] [0 fy cy] [0 0 1]] (stride 3 or 4)."""
    fx, skew, cx = m[0], m[1], m[2]
    zero_a, fy, cy = m[stride], m[stride + 1], m[stride + 2]
    zero_b, zero_c, one = m[2 * stride], m[2 * stride + 1], m[2 * stride + 2]
    if not (fx > 0 and fy > 0):
        raise CameraInfoError(path, name, f"focal lengths must be positive, got {fx}, {fy}")
    if skew != 0:
        raise CameraInfoError(path, name, f"skew must be 0 (not supported), got {skew}")
    if (zero_a, zero_b, zero_c, one) != (0.0, 0.0, 0.0, 1.0):
        raise CameraInfoError(path, name, "must be [[fx 0 cx] [0 fy cy] [0 0 1]]")
    return fx, fy, cx, cy


def camera_from_dict(data: Any, path: str = "<camera info>") -> tuple[CameraModel, str]:
    """The camera model and name in a parsed camera-info mapping (see the module docstring)."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else type(data).__name__
        raise CameraInfoError(path, "<file>", f"must hold a mapping of fields, got {kind}")
    for name in FIELDS:
        if name not in data:
            raise CameraInfoError(path, name, "missing")
    unknown = sorted(str(k) for k in data if k not in FIELDS)
    if unknown:
        raise CameraInfoError(path, unknown[0], "unknown field")
    size = []
    for name in ("image_width", "image_height"):
        v = data[name]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_SIDE_PX:
            raise CameraInfoError(
                path, name, f"must be an integer in [1, {MAX_SIDE_PX}], got {v!r}"
            )
        size.append(v)
    name = data["camera_name"]
    if not isinstance(name, str) or not name.strip() or len(name) > 256:
        raise CameraInfoError(path, "camera_name", f"must be a non-empty string, got {name!r}")
    model = data["distortion_model"]
    if model not in DISTORTION_MODELS:
        raise CameraInfoError(
            path, "distortion_model", f"must be one of {sorted(DISTORTION_MODELS)}, got {model!r}"
        )
    k = _pinhole(_matrix(data, "camera_matrix", 3, 3, path), 3, "camera_matrix", path)
    n = DISTORTION_MODELS[model]
    dist = _matrix(data, "distortion_coefficients", 1, n, path)
    rect = _matrix(data, "rectification_matrix", 3, 3, path)
    proj = _matrix(data, "projection_matrix", 3, 4, path)
    p = _pinhole(proj, 4, "projection_matrix", path)
    if proj[3] != 0 or proj[7] != 0 or proj[11] != 0:
        raise CameraInfoError(
            path,
            "projection_matrix",
            "Tx, Ty, Tz must be 0 (a stereo pair's second camera: not supported)",
        )
    w, h = size
    try:
        return CameraModel(
            CameraIntrinsics(w, h, *k), model, tuple(dist), CameraIntrinsics(w, h, *p), tuple(rect)
        ), name.strip()
    except ValueError as exc:
        raise CameraInfoError(path, "<file>", str(exc)) from None


def load_camera_info(path: str | os.PathLike[str]) -> tuple[CameraModel, str]:
    """The camera model and camera name a camera-info YAML file holds.

    Raises
    ------
    CameraInfoError
        Missing or unreadable file, bad YAML, a missing, unknown or malformed field.
    """
    text = os.fspath(path)
    try:
        raw = Path(text).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CameraInfoError(text, "<file>", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CameraInfoError(text, "<file>", f"cannot read: {exc}") from None
    try:
        data = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CameraInfoError(text, "<file>", f"bad YAML: {first}") from None
    return camera_from_dict(data, text)


def camera_info_dict(camera: CameraModel, name: str) -> dict[str, Any]:
    """The camera-info mapping of ``camera`` (what ``write_camera_info`` writes)."""
    k, p = camera.intrinsics, camera.stream
    return {
        "image_width": k.width_px,
        "image_height": k.height_px,
        "camera_name": name,
        "camera_matrix": {
            "rows": 3,
            "cols": 3,
            "data": [k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0],
        },
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": {
            "rows": 1,
            "cols": len(camera.distortion),
            "data": list(camera.distortion),
        },
        "rectification_matrix": {"rows": 3, "cols": 3, "data": list(camera.rectification)},
        "projection_matrix": {
            "rows": 3,
            "cols": 4,
            "data": [p.fx_px, 0.0, p.cx_px, 0.0, 0.0, p.fy_px, p.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
        },
    }


def write_camera_info(
    path: str | os.PathLike[str], camera: CameraModel, name: str, comment: str = ""
) -> None:
    """Write ``camera`` as a camera-info YAML file, atomically (temporary file + rename).

    ``comment`` lines go first, as ``#`` comments (e.g. the calibration's error).
    """
    target = Path(path)
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    text = head + yaml.safe_dump(
        camera_info_dict(camera, name), sort_keys=False, default_flow_style=None
    )
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the file from other users
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
