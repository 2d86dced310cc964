"""Camera calibration from views of a chessboard or ChArUco board (Zhang's method).

``find_board`` finds a board's inner corners in one image; ``select_views`` keeps the
views that add something (near-duplicates, e.g. consecutive video frames, are dropped
and the kept ones spread over position, size and tilt); ``calibrate`` estimates the
intrinsics and distortion (OpenCV's pinhole ``plumb_bob`` or fisheye ``equidistant``
model) with the RMS reprojection error; ``Rectifier`` undoes the distortion of a frame.

Boards are counted in squares (``cols`` x ``rows``), for both kinds, as they are seen and
as ``cv2.aruco.CharucoBoard`` counts them; the corners found are the inner ones,
``(cols - 1) x (rows - 1)``. Board coordinates are metres in the board plane, origin at
the first inner corner. A view that is not found, or a calibration that cannot be made,
is a falsy value carrying its reason, not an exception.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import CameraIntrinsics, CameraModel
from helipad.image import to_gray

BOARD_KINDS = ("chessboard", "charuco")
#: Camera model -> its ROS ``distortion_model`` name.
CAMERA_MODELS = {"pinhole": "plumb_bob", "fisheye": "equidistant"}
#: Fewest distinct views a calibration is made from.
MIN_VIEWS = 8
#: Fewest of them with the board visibly tilted: with the board always square to the
#: camera the focal length cannot be told from the board's distance (Zhang's method).
MIN_TILTED_VIEWS = 3
#: A view is tilted when one pair of opposite board edges differs in length by >= 5 %.
MIN_TILT = 0.05
#: Two views closer than this in ``view_features`` (L1) count as one.
MIN_VIEW_DISTANCE = 0.08
#: Fewest ChArUco corners a view needs to be used.
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Attributes
    ----------
    kind : str
        ``chessboard`` or ``charuco``.
    cols, rows : int
        Squares across and down (>= 3 each).
    square_m : float
        Side of one square, metres.
    marker_m : float
        Side of a ChArUco marker, metres (0: 0.75 of the square).
    dictionary : str
        ChArUco marker dictionary, a ``cv2.aruco.DICT_*`` name.
    """

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.kind not in BOARD_KINDS:
            raise ValueError(f"kind must be one of {BOARD_KINDS}, got {self.kind!r}")
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"cols and rows must be >= 3 squares, got {self.cols}x{self.rows}")
        if not (np.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"square_m must be positive, got {self.square_m}")
        if self.kind == "charuco":
            if self.marker_m == 0:
                object.__setattr__(self, "marker_m", 0.75 * self.square_m)
            if not 0 < self.marker_m < self.square_m:
                raise ValueError(
                    f"marker_m must be in (0, square_m={self.square_m}), got {self.marker_m}"
                )
            if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
                raise ValueError(f"dictionary: unknown ArUco dictionary {self.dictionary!r}")
            n_markers = (self.cols * self.rows) // 2
            if n_markers > _dictionary(self.dictionary).bytesList.shape[0]:
                raise ValueError(
                    f"dictionary {self.dictionary} has too few markers for a "
                    f"{self.cols}x{self.rows} board ({n_markers} needed)"
                )

    @property
    def pattern_size(self) -> tuple[int, int]:
        """Inner corners across and down (OpenCV's ``patternSize``)."""
        return self.cols - 1, self.rows - 1

    def corners_m(self) -> NDArray[np.float64]:
        """All inner corners ``(N, 3)`` in board metres, row by row (z = 0)."""
        nx, ny = self.pattern_size
        j, i = np.mgrid[0:ny, 0:nx]
        xy = np.stack([i.ravel(), j.ravel()], axis=1) * self.square_m
        return np.hstack([xy, np.zeros((nx * ny, 1))])


@dataclass(frozen=True)
class BoardView:
    """The board corners found in one image (falsy, with ``reason``, when none were).

    Attributes
    ----------
    object_m : (N, 3) ndarray
        The corners in board metres.
    image_uv : (N, 2) ndarray
        Where they are in the image, pixels.
    reason : str
        Why nothing was found ("" when found).
    """

    object_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    image_uv: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    reason: str = ""

    def __bool__(self) -> bool:
        return len(self.image_uv) > 0


@functools.lru_cache(maxsize=8)
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@functools.lru_cache(maxsize=8)
def _charuco_detector(board: Board) -> cv2.aruco.CharucoDetector:
    target = cv2.aruco.CharucoBoard(
        (board.cols, board.rows), board.square_m, board.marker_m, _dictionary(board.dictionary)
    )
    return cv2.aruco.CharucoDetector(target)


def charuco_board_image(board: Board, px_per_square: int, margin_px: int = 0) -> NDArray[np.uint8]:
    """The ChArUco board drawn by OpenCV, ``px_per_square`` pixels a square (for printing)."""
    if board.kind != "charuco":
        raise ValueError(f"board must be a charuco board, got {board.kind}")
    target = cv2.aruco.CharucoBoard(
        (board.cols, board.rows), board.square_m, board.marker_m, _dictionary(board.dictionary)
    )
    size = (board.cols * px_per_square + 2 * margin_px, board.rows * px_per_square + 2 * margin_px)
    return np.asarray(target.generateImage(size, marginSize=margin_px), dtype=np.uint8)


def find_board(image: ArrayLike, board: Board) -> BoardView:
    """Find ``board``'s inner corners in a grey or BGR ``image``.

    A chessboard must be seen whole (``cv2.findChessboardCorners`` then
    ``cv2.cornerSubPix``); a ChArUco board may be partly hidden, at least
    ``MIN_CHARUCO_CORNERS`` of its corners seen.
    """
    gray = to_gray(image)
    if board.kind == "chessboard":
        flags = (
            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        )
        ok, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
        if not ok or corners is None:
            return BoardView(reason="chessboard not found")
        uv = np.asarray(corners, np.float32).reshape(-1, 2)
        return BoardView(board.corners_m(), _refine(gray, uv, _spacing_px(uv)))
    corners, ids, _, _ = _charuco_detector(board).detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        n = 0 if ids is None else len(ids)
        return BoardView(reason=f"{n} ChArUco corners found, {MIN_CHARUCO_CORNERS} needed")
    ids = ids.ravel()
    nx = board.pattern_size[0]
    if len(np.unique(ids % nx)) < 2 or len(np.unique(ids // nx)) < 2:
        # One row or column of corners: no homography, no view of the plane.
        return BoardView(reason=f"{len(ids)} ChArUco corners, all on one line")
    return BoardView(board.corners_m()[ids], corners.reshape(-1, 2).astype(np.float64))


def _spacing_px(uv: NDArray[np.float32]) -> float:
    """The smallest distance between two of the corners ``uv``, pixels."""
    d = np.linalg.norm(uv[:, None, :].astype(np.float64) - uv[None, :, :], axis=2)
    d[np.diag_indices(len(uv))] = np.inf
    return float(d.min())


def _refine(
    gray: NDArray[np.uint8], uv: NDArray[np.float32], spacing_px: float
) -> NDArray[np.float64]:
    """Sub-pixel corners, the search window under half the nearest-corner spacing (a
    wider window would reach the neighbouring corner and pull towards it)."""
    half = int(np.clip(0.4 * spacing_px, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    out = cv2.cornerSubPix(
        gray, uv.reshape(-1, 1, 2).astype(np.float32).copy(), (half, half), (-1, -1), criteria
    )
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def view_features(view: BoardView, width_px: int, height_px: int) -> NDArray[np.float64]:
    """Where the board is, how big and how tilted: ``(x, y, size, tilt_x, tilt_y)``.

    The bounding box (in board metres) of the corners found is mapped into the image by
    the board-to-image homography; x, y are its centre over the image size, size the
    square root of its area over the image's, tilt_x and tilt_y the log ratios of its
    opposite edges (0 when the board is square to the camera).
    """
    obj, uv = view.object_m[:, :2], view.image_uv
    h, _ = cv2.findHomography(obj, uv, 0)
    if h is None:
        raise ValueError("the view's corners are degenerate (collinear)")
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    q = cv2.perspectiveTransform(box.reshape(-1, 1, 2), h).reshape(4, 2)
    edge = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)  # top, right, bottom, left
    area = 0.5 * abs(np.dot(q[:, 0], np.roll(q[:, 1], -1)) - np.dot(q[:, 1], np.roll(q[:, 0], -1)))
    centre = q.mean(axis=0)
    return np.array(
        [
            centre[0] / width_px,
            centre[1] / height_px,
            np.sqrt(area / (width_px * height_px)),
            np.log(edge[1] / edge[3]),
            np.log(edge[2] / edge[0]),
        ]
    )


def select_views(
    features: ArrayLike, max_views: int = 40, min_distance: float = MIN_VIEW_DISTANCE
) -> list[int]:
    """Indices of the views to calibrate from: distinct, and spread when there are many.

    Farthest-point sampling over ``features`` (rows of ``view_features``), starting from
    the first view; stops at ``max_views`` or when every remaining view is within
    ``min_distance`` (L1) of one already kept.
    """
    f = np.asarray(features, dtype=np.float64).reshape(-1, 5)
    if len(f) == 0:
        return []
    keep = [0]
    dist = np.abs(f - f[0]).sum(axis=1)
    while len(keep) < max_views:
        i = int(np.argmax(dist))
        if dist[i] < min_distance:
            break
        keep.append(i)
        dist = np.minimum(dist, np.abs(f - f[i]).sum(axis=1))
    return sorted(keep)


@dataclass(frozen=True)
class Calibration:
    """A calibration (falsy, with ``reason``, when none could be made).

    Attributes
    ----------
    camera : CameraModel or None
        Intrinsics, distortion and the rectified camera (same K, see ``calibrate``).
    rms_px : float
        RMS reprojection error over every corner of every view used, pixels.
    view_rms_px : tuple of float
        The same per view used.
    views_used : int
    reason : str
        Why no calibration was made ("" when one was).
    """

    camera: CameraModel | None = None
    rms_px: float = float("nan")
    view_rms_px: tuple[float, ...] = ()
    views_used: int = 0
    reason: str = ""

    def __bool__(self) -> bool:
        return self.camera is not None


def check_views(features: ArrayLike) -> str:
    """Why these views cannot make a calibration ("" when they can)."""
    f = np.asarray(features, dtype=np.float64).reshape(-1, 5)
    if len(f) < MIN_VIEWS:
        return f"{len(f)} distinct board views, at least {MIN_VIEWS} needed"
    tilted = int(np.sum(np.max(np.abs(f[:, 3:]), axis=1) >= MIN_TILT))
    if tilted < MIN_TILTED_VIEWS:
        return (
            f"only {tilted} views with the board tilted to the camera, at least "
            f"{MIN_TILTED_VIEWS} needed (tilt the board by 20 degrees or more)"
        )
    return ""


def calibrate(
    views: list[BoardView], width_px: int, height_px: int, model: str = "pinhole"
) -> Calibration:
    """Intrinsics and distortion from board views of one camera.

    ``pinhole``: ``cv2.calibrateCamera`` (k1, k2, p1, p2, k3, zero skew). ``fisheye``:
    ``cv2.fisheye.calibrate`` (k1..k4, zero skew). The rectified camera keeps K (the
    rectified image has the calibrated focal lengths and centre; a distorted rim is
    cropped), so ``camera.stream`` equals ``camera.intrinsics``.
    """
    if model not in CAMERA_MODELS:
        raise ValueError(f"model must be one of {sorted(CAMERA_MODELS)}, got {model!r}")
    if width_px < 1 or height_px < 1:
        raise ValueError(f"image size must be positive, got {width_px}x{height_px}")
    used = [v for v in views if v]
    if len(used) < MIN_VIEWS:
        return Calibration(reason=f"{len(used)} board views, at least {MIN_VIEWS} needed")
    obj = [v.object_m.astype(np.float64).reshape(-1, 1, 3) for v in used]
    img = [v.image_uv.astype(np.float64).reshape(-1, 1, 2) for v in used]
    size = (int(width_px), int(height_px))
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-7)
    try:
        if model == "pinhole":
            _, k, d, rvecs, tvecs = cv2.calibrateCamera(
                [o.astype(np.float32) for o in obj],
                [i.astype(np.float32) for i in img],
                size,
                None,
                None,
                criteria=criteria,
            )
        else:
            flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
            _, k, d, rvecs, tvecs = cv2.fisheye.calibrate(
                obj, img, size, np.eye(3), np.zeros((4, 1)), flags=flags, criteria=criteria
            )
    except cv2.error as exc:
        last = str(exc).strip().splitlines()[-1]
        return Calibration(reason=f"OpenCV could not calibrate: {last}")
    d = np.asarray(d, dtype=np.float64).ravel()[: (5 if model == "pinhole" else 4)]
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d)) and k[0, 0] > 0 and k[1, 1] > 0):
        return Calibration(reason="the calibration diverged (non-finite or negative focal length)")
    intr = CameraIntrinsics(
        size[0], size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    )
    camera = CameraModel(intr, CAMERA_MODELS[model], tuple(float(x) for x in d))
    per_view, sq_sum, n = [], 0.0, 0
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        if model == "pinhole":
            proj, _ = cv2.projectPoints(o, r, t, k, d)
        else:
            proj, _ = cv2.fisheye.projectPoints(o, r, t, k, d)
        err = np.sum((proj.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, axis=1)
        per_view.append(float(np.sqrt(err.mean())))
        sq_sum, n = sq_sum + float(err.sum()), n + len(err)
    return Calibration(camera, float(np.sqrt(sq_sum / n)), tuple(per_view), len(used))


class Rectifier:
    """Undistorts frames of a ``CameraModel`` into its rectified camera (``camera.stream``).

    The maps are computed once (``cv2.initUndistortRectifyMap`` or its fisheye twin);
    each call is one ``cv2.remap``.
    """

    def __init__(self, camera: CameraModel) -> None:
        raw, out = camera.intrinsics, camera.stream
        r = np.asarray(camera.rectification, dtype=np.float64).reshape(3, 3)
        d = np.asarray(camera.distortion, dtype=np.float64)
        size = (raw.width_px, raw.height_px)
        init = (
            cv2.fisheye.initUndistortRectifyMap if camera.fisheye else cv2.initUndistortRectifyMap
        )
        self.map1, self.map2 = init(raw.matrix, d, r, out.matrix, size, cv2.CV_16SC2)
        self.size = size

    def __call__(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """The rectified frame (same size and type as ``image``)."""
        h, w = image.shape[:2]
        if (w, h) != self.size:
            raise ValueError(f"image is {w}x{h}, the camera model {self.size[0]}x{self.size[1]}")
        return np.asarray(cv2.remap(image, self.map1, self.map2, cv2.INTER_LINEAR), np.uint8)
