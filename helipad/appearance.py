"""Appearance front-end: any pad's frame as the grey image the detector expects.

The paper's detector (section 2.1) looks for a bright ring around a bright H
on a dark ground. A pad's profile says how its H and ring differ from the
disc they are painted on (``PadSpec.marking``, ``PadSpec.projection_bgr``);
``pad_gray`` maps a frame through that so H and ring come out bright and the
disc dark, whatever the pad's colours, and the detector runs unchanged:

* grey frame: as is when the marking is lighter than the disc, inverted when
  it is darker (a black H on white paper);
* BGR frame, no projection: the frame's grey levels (``cv2.COLOR_BGR2GRAY``,
  exactly what the detector used before), inverted for a dark marking;
* BGR frame with ``projection_bgr = w``: ``gray = offset + w . bgr`` with
  ``w`` scaled to ``sum |w| = 1`` and ``offset = 255 * sum of |negative w|``,
  which maps the whole BGR cube onto 0-255 without clipping, so no exposure
  saturates the projection that the frame itself did not;
* a map with an offset (an inverted frame, a projection with a negative
  weight) is then shifted down so the frame's darkest half percent is black
  (``_floor_to_black``), as the disc of a grey pad is: in dim light the offset
  alone would hold the disc well above black. A projection with no negative
  weight takes a dim disc towards black by itself and is left as it is.

The projection is linear on purpose: Otsu's threshold (per crop) and the
detector's Canny levels (relative to each octave's spread) are unchanged by
an affine map of positive slope, so exposure and gain mean what they meant
on grey frames.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.image import check_frame, to_gray

if TYPE_CHECKING:
    from helipad.pad import PadSpec

#: The grey conversion the detector used on BGR frames (OpenCV's BGR2GRAY, ITU-R 601).
LUMINANCE_BGR = (0.114, 0.587, 0.299)

#: ``_floor_to_black``: this fraction of a mapped frame's pixels ends up black.
_FLOOR_FRACTION = 0.005

#: Regularisation of ``fit_projection``: the within-class scatter is shrunk
#: this far towards its mean variance, and this much variance (grey levels
#: squared) is added, so a clean render (almost no scatter) or a pad whose two
#: colours differ along one channel only still gives a well-posed direction.
_SHRINK = 0.3
_MIN_VARIANCE = 16.0


def projection_matrix(weights_bgr: ArrayLike) -> NDArray[np.float32]:
    """The ``(1, 4)`` affine map ``[wB, wG, wR, offset]`` of a colour projection.

    Scaled to ``sum |w| = 1`` with the offset that maps the BGR cube onto
    0-255 exactly (module docstring).
    """
    w = np.asarray(weights_bgr, dtype=np.float64).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)) or not np.any(w):
        raise ValueError(f"weights_bgr must be 3 finite weights, not all 0, got {weights_bgr!r}")
    w = w / np.abs(w).sum()
    offset = -255.0 * w[w < 0].sum()
    return np.array([[w[0], w[1], w[2], offset]], dtype=np.float32)


def project(image_bgr: NDArray[np.uint8], weights_bgr: ArrayLike) -> NDArray[np.uint8]:
    """A BGR frame through a colour projection, ``(H, W)`` uint8 (module docstring)."""
    img = np.asarray(image_bgr)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image_bgr must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    out = cv2.transform(img, projection_matrix(weights_bgr))
    return np.ascontiguousarray(out.reshape(img.shape[:2]))


def pad_gray(image: NDArray[np.uint8], pad: PadSpec) -> NDArray[np.uint8]:
    """The frame as a grey image in which the pad's H and ring are bright, its disc dark.

    Parameters
    ----------
    image : ndarray, (H, W) or (H, W, 3) or (H, W, 1) uint8
        Grey or BGR frame.
    pad : PadSpec
        Its ``marking`` and ``projection_bgr`` say how (module docstring).

    Returns
    -------
    ndarray, (H, W) uint8
        For a light-marked pad without a projection: exactly the grey frame
        the detector used before appearance existed (the same array when the
        input is grey).
    """
    arr = check_frame(image)
    if arr.ndim == 3 and pad.projection_bgr is not None:
        projected = project(arr, pad.projection_bgr)
        # only a map with an offset lifts a dim frame off black (module docstring)
        offset = float(projection_matrix(pad.projection_bgr)[0, 3])
        return _floor_to_black(projected) if offset > 0 else projected
    arr = to_gray(arr)
    if pad.marking == "dark":
        return _floor_to_black(np.asarray(cv2.bitwise_not(arr)))
    return arr


def _floor_to_black(gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Shift a mapped frame down so its darkest ``_FLOOR_FRACTION`` is black.

    The detector pads a crop cut by the frame edge with black and thresholds
    it at Otsu's level: when the disc maps well above black (an inverted
    white sheet in dim light, an orange disc through its projection), Otsu
    splits the padding from everything else and the ring is lost. An offset
    changes nothing else (the Canny levels follow the frame's spread).
    """
    hist = np.cumsum(cv2.calcHist([gray], [0], None, [256], [0, 256]).ravel())
    floor = int(np.searchsorted(hist, _FLOOR_FRACTION * hist[-1]))
    if floor == 0:
        return gray
    # cv2's stub lists arrays only for src2; OpenCV takes a scalar there too.
    return np.asarray(cv2.subtract(gray, floor))  # type: ignore[call-overload]


def projection_from_colors(
    marking_bgr: ArrayLike, disc_bgr: ArrayLike
) -> tuple[float, float, float]:
    """The projection along the difference of two nominal colours, ``sum |w| = 1``.

    For a profile drawn from its design colours (no photo to learn from).
    """
    d = np.asarray(marking_bgr, dtype=np.float64) - np.asarray(disc_bgr, dtype=np.float64)
    if d.shape != (3,) or not np.any(d):
        raise ValueError("marking_bgr and disc_bgr must be two different BGR colours")
    # Three weights: d.shape is (3,) (checked above).
    return cast(
        "tuple[float, float, float]", tuple(round(float(v), 4) for v in d / np.abs(d).sum())
    )


def fit_projection(
    marking_bgr: ArrayLike, disc_bgr: ArrayLike
) -> tuple[tuple[float, float, float], float]:
    """Learn the colour projection that best separates marking pixels from disc pixels.

    Fisher's linear discriminant over BGR, ``w = S^-1 (mu_marking - mu_disc)``,
    with the within-class scatter ``S`` regularised (``_SHRINK``,
    ``_MIN_VARIANCE``), signed so the marking projects brighter, scaled to
    ``sum |w| = 1``.

    Parameters
    ----------
    marking_bgr, disc_bgr : array_like, (N, 3) and (M, 3)
        BGR samples of the H and ring, and of the disc between them.

    Returns
    -------
    weights : (float, float, float)
    separation : float
        ``d'`` along ``w``: mean difference over the pooled standard deviation.
    """
    a = np.asarray(marking_bgr, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(disc_bgr, dtype=np.float64).reshape(-1, 3)
    if len(a) < 8 or len(b) < 8:
        raise ValueError("fit_projection needs at least 8 samples of each class")
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    scatter = np.cov(a, rowvar=False) + np.cov(b, rowvar=False)
    scatter = (1 - _SHRINK) * scatter + _SHRINK * np.trace(scatter) / 3 * np.eye(3)
    scatter += _MIN_VARIANCE * np.eye(3)
    w = np.linalg.solve(scatter, mu_a - mu_b)
    if not np.any(w):
        raise ValueError("the two classes have the same mean colour")
    w /= np.abs(w).sum()
    return (float(w[0]), float(w[1]), float(w[2])), separation(a, b, w)


def separation(marking_bgr: ArrayLike, disc_bgr: ArrayLike, weights_bgr: ArrayLike) -> float:
    """``d'`` of two BGR sample sets along a projection (scale-free)."""
    w = np.asarray(weights_bgr, dtype=np.float64)
    pa = np.asarray(marking_bgr, dtype=np.float64).reshape(-1, 3) @ w
    pb = np.asarray(disc_bgr, dtype=np.float64).reshape(-1, 3) @ w
    pooled = np.sqrt(0.5 * (pa.var() + pb.var())) + 1e-9 * np.abs(w).sum()
    return float((pa.mean() - pb.mean()) / pooled)
