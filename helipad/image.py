"""Checking a camera frame and turning it grey: one set of checks for every library entry."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray


def check_frame(image: Any, name: str = "image", *, min_side_px: int = 1) -> NDArray[np.uint8]:
    """``image`` as a uint8 grey ``(H, W)`` or BGR ``(H, W, 3)`` frame.

    A grey frame comes back as it is (the same array); ``(H, W, 1)`` comes back as
    ``(H, W)``.

    Raises
    ------
    ValueError
        Naming ``name``: not a numpy array, not uint8, another shape, or a side shorter
        than ``min_side_px``.
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{name} must be a uint8 numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8, got {image.dtype}")
    arr: NDArray[np.uint8] = image
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"{name} must be (H, W), (H, W, 1) or (H, W, 3), got shape {image.shape}")
    if min(arr.shape[:2]) < min_side_px:
        raise ValueError(
            f"{name} must be at least {min_side_px}x{min_side_px} pixels, got shape {image.shape}"
        )
    return arr


def to_gray(image: Any, name: str = "image", *, min_side_px: int = 1) -> NDArray[np.uint8]:
    """``image`` checked (:func:`check_frame`) and grey ``(H, W)``, C-contiguous.

    BGR goes through ``cv2.COLOR_BGR2GRAY`` (ITU-R BT.601 luma); a contiguous grey
    frame comes back as it is.
    """
    arr = check_frame(image, name, min_side_px=min_side_px)
    if arr.ndim == 3:
        return np.asarray(cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    return np.ascontiguousarray(arr)
