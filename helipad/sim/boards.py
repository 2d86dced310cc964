"""Calibration boards seen by a known camera: views with a known answer for ``calibrate``.

Each output pixel is traced exactly: undistorted through the camera model (pinhole
``plumb_bob`` or fisheye ``equidistant``), its ray met with the board plane, the board's
printed image sampled there. Frames are rendered at twice the size and area-averaged
down (anti-aliasing), then mildly blurred and noised like a real sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.calibrate import Board, charuco_board_image
from helipad.camera import CameraIntrinsics, CameraModel

#: Supersampling factor of the renderer.
SUPERSAMPLE = 2
#: Spacing (supersampled pixels) of the grid the undistortion is solved on.
GRID_PX = 4
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


@dataclass(frozen=True)
class BoardPose:
    """Board -> camera: ``X_c = R(rvec) X_b + tvec`` (Rodrigues vector, metres)."""

    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]


def board_texture(board: Board, px_per_square: int = 32) -> tuple[NDArray[np.uint8], float]:
    """The printed board (one white square of margin all round) and where its first inner
    corner is, in texture pixels from the top-left edge along both axes."""
    margin = px_per_square
    if board.kind == "charuco":
        return charuco_board_image(board, px_per_square, margin), 2.0 * px_per_square
    j, i = np.mgrid[0 : board.rows * px_per_square, 0 : board.cols * px_per_square]
    squares = ((i // px_per_square + j // px_per_square) % 2 == 1).astype(np.uint8) * 255
    tex = np.full((squares.shape[0] + 2 * margin, squares.shape[1] + 2 * margin), 255, np.uint8)
    tex[margin:-margin, margin:-margin] = squares
    # The first square is black (i, j = 0 gives 0): OpenCV's findChessboardCorners layout.
    return tex, float(margin + px_per_square)


def project(
    camera: CameraModel, pose: BoardPose, points_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Board points ``(N, 3)`` to raw-image pixels ``(N, 2)`` through ``camera``."""
    k, d = camera.intrinsics.matrix, np.asarray(camera.distortion)
    obj = np.asarray(points_m, dtype=np.float64).reshape(-1, 1, 3)
    if camera.fisheye:
        r, t = pose.rvec.reshape(3, 1), pose.tvec.reshape(3, 1)
        uv, _ = cv2.fisheye.projectPoints(obj, r, t, k, d)
    else:
        uv, _ = cv2.projectPoints(obj, pose.rvec, pose.tvec, k, d)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def _outline_m(board: Board) -> NDArray[np.float64]:
    s = board.square_m
    lo, hi = -2 * s, np.array([(board.cols) * s, (board.rows) * s])  # margin included
    pts = [(x, y) for x in np.linspace(lo, hi[0], 9) for y in (lo, hi[1])]
    pts += [(x, y) for y in np.linspace(lo, hi[1], 9) for x in (lo, hi[0])]
    return np.array([(x, y, 0.0) for x, y in pts])


def random_poses(
    board: Board,
    camera: CameraModel,
    n: int,
    rng: np.random.Generator,
    *,
    max_tilt_deg: float = 40.0,
    fill: tuple[float, float] = (0.4, 0.7),
) -> list[BoardPose]:
    """``n`` poses with the whole board (margin included) in view, tilted up to
    ``max_tilt_deg`` about a random axis, its width ``fill`` of the image's."""
    cam = camera.intrinsics
    width_m = (board.cols + 2) * board.square_m
    centre_b = np.array(
        [(board.cols - 2) / 2 * board.square_m, (board.rows - 2) / 2 * board.square_m, 0.0]
    )
    outline = _outline_m(board)
    poses: list[BoardPose] = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        z = cam.fx_px * width_m / (rng.uniform(*fill) * cam.width_px)
        u, v = rng.uniform(0.35, 0.65) * cam.width_px, rng.uniform(0.35, 0.65) * cam.height_px
        centre_c = z * np.array([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, 1.0])
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt = np.radians(rng.uniform(0, max_tilt_deg))
        r_tilt, _ = cv2.Rodrigues(tilt * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]))
        r_roll, _ = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)]))
        rot = r_roll @ r_tilt
        pose = BoardPose(cv2.Rodrigues(rot)[0].ravel(), centre_c - rot @ centre_b)
        pts_c = outline @ rot.T + pose.tvec
        if np.any(pts_c[:, 2] <= 0.05):
            continue
        uv = project(camera, pose, outline)
        inside = (
            (uv[:, 0] > 4)
            & (uv[:, 0] < cam.width_px - 5)
            & (uv[:, 1] > 4)
            & (uv[:, 1] < cam.height_px - 5)
        )
        if np.all(inside):
            poses.append(pose)
    if len(poses) < n:
        raise ValueError(f"only {len(poses)} of {n} poses keep the board in view")
    return poses


class BoardRenderer:
    """Renders ``board`` through ``camera`` (the per-pixel rays are computed once)."""

    def __init__(self, board: Board, camera: CameraModel, px_per_square: int = 32) -> None:
        self.board, self.camera = board, camera
        self.texture, self._first_px = board_texture(board, px_per_square)
        self._px_per_m = px_per_square / board.square_m
        cam, s = camera.intrinsics, SUPERSAMPLE
        # Pixel centres of the supersampled image; its K maps the same rays (area-average
        # down: small pixel i covers big pixels s*i .. s*i+s-1).
        half = (s - 1) / 2
        big = CameraIntrinsics(
            cam.width_px * s,
            cam.height_px * s,
            cam.fx_px * s,
            cam.fy_px * s,
            cam.cx_px * s + half,
            cam.cy_px * s + half,
        )
        d = np.asarray(camera.distortion)
        if camera.fisheye or any(d):
            # Undistortion is smooth: solve it on a grid every GRID_PX pixels and
            # interpolate (error far below a thousandth of a pixel).
            gh, gw = -(-big.height_px // GRID_PX) + 1, -(-big.width_px // GRID_PX) + 1
            v, u = np.mgrid[0:gh, 0:gw].astype(np.float64) * GRID_PX
            grid = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            if camera.fisheye:
                xy = cv2.fisheye.undistortPoints(grid, big.matrix, d)
            else:
                xy = cv2.undistortPoints(grid, big.matrix, d, criteria=_UNDISTORT_CRITERIA)
            xy = xy.reshape(gh, gw, 2)
            # resize maps corner samples to corner samples only with an explicit remap:
            # pixel (u, v) sits at grid coordinate (u / GRID_PX, v / GRID_PX).
            pv, pu = np.mgrid[0 : big.height_px, 0 : big.width_px].astype(np.float32) / GRID_PX
            x = cv2.remap(xy[..., 0].astype(np.float32), pu, pv, cv2.INTER_LINEAR)
            y = cv2.remap(xy[..., 1].astype(np.float32), pu, pv, cv2.INTER_LINEAR)
            rays_xy = np.dstack([x, y])
        else:
            v, u = np.mgrid[0 : big.height_px, 0 : big.width_px].astype(np.float64)
            rays_xy = big.normalise(np.dstack([u, v])).astype(np.float32)
        self._rays_xy = np.ascontiguousarray(rays_xy, dtype=np.float32)  # (H, W, 2)
        r = self._rays_xy.astype(np.float64)
        self._rim = np.concatenate([r[0], r[-1], r[:, 0], r[:, -1]])

    def render(
        self,
        pose: BoardPose,
        rng: np.random.Generator | None = None,
        *,
        blur_sigma_px: float = 0.6,
        noise_sigma: float = 2.0,
    ) -> NDArray[np.uint8]:
        """The grey frame of the board at ``pose`` (background mid-grey)."""
        rot, _ = cv2.Rodrigues(np.asarray(pose.rvec, dtype=np.float64))
        h = np.column_stack([rot[:, 0], rot[:, 1], pose.tvec])  # board (x, y, 1) -> ray
        to_tex = np.array(
            [
                [self._px_per_m, 0, self._first_px - 0.5],
                [0, self._px_per_m, self._first_px - 0.5],
                [0, 0, 1],
            ]
        )
        m = to_tex @ np.linalg.inv(h)  # ray (x, y, 1) -> texture pixel centres
        maps = cv2.perspectiveTransform(self._rays_xy, m)
        # w (linear in the ray) is least on the image's rim: test there, the whole frame
        # only when the plane's horizon is in view (rays meeting the plane behind).
        if (self._rim @ m[2, :2] + m[2, 2]).min() <= 1e-9:
            w = cv2.transform(self._rays_xy, m[2:3].astype(np.float32))
            maps[w <= 1e-9] = -1e4
        big = cv2.remap(
            self.texture,
            maps,
            None,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=128,
        )
        cam = self.camera.intrinsics
        img = cv2.resize(big, (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA)
        out = img.astype(np.float64)
        if blur_sigma_px > 0:
            out = np.asarray(cv2.GaussianBlur(out, (0, 0), blur_sigma_px), np.float64)
        if rng is not None and noise_sigma > 0:
            out = out + rng.normal(0.0, noise_sigma, out.shape)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
