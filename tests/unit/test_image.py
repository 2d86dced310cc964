import cv2
import numpy as np
import pytest

from helipad.image import check_frame, to_gray


def test_grey_comes_back_as_is_and_bgr_through_bt601_luma():
    rng = np.random.default_rng(7)
    grey = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    bgr = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    assert to_gray(grey) is grey
    assert np.array_equal(to_gray(grey[..., None]), grey)
    assert np.array_equal(to_gray(bgr), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    assert check_frame(bgr) is bgr


@pytest.mark.parametrize(
    ("image", "word"),
    [
        ([[0, 1], [2, 3]], "numpy array"),
        (np.zeros((40, 40), np.float32), "uint8"),
        (np.zeros((40, 40, 4), np.uint8), "shape"),
        (np.zeros(40, np.uint8), "shape"),
        (np.zeros((20, 40), np.uint8), "32x32"),
    ],
)
def test_bad_frames_are_refused_naming_the_argument(image, word):
    with pytest.raises(ValueError, match=f"frame .*{word}|{word}") as err:
        to_gray(image, "frame", min_side_px=32)
    assert str(err.value).startswith("frame ")
