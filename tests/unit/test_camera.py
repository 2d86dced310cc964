import numpy as np
import pytest

from helipad.camera import BEBOP2, CameraIntrinsics


def test_principal_point_normalises_to_origin():
    assert np.allclose(BEBOP2.normalise([BEBOP2.cx_px, BEBOP2.cy_px]), [0.0, 0.0])


def test_normalise_and_denormalise_are_inverse():
    uv = np.random.default_rng(0).uniform(0, 800, size=(50, 2))
    assert np.allclose(BEBOP2.denormalise(BEBOP2.normalise(uv)), uv)


def test_project_point_one_metre_right_at_unit_depth():
    uv = BEBOP2.project([1.0, 0.0, 1.0])
    assert np.allclose(uv, [BEBOP2.cx_px + BEBOP2.fx_px, BEBOP2.cy_px])


def test_project_rejects_points_behind_camera():
    with pytest.raises(ValueError, match="in front"):
        BEBOP2.project([0.0, 0.0, -1.0])


def test_bad_shapes_and_sizes_are_rejected():
    with pytest.raises(ValueError, match="uv"):
        BEBOP2.normalise([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="size"):
        CameraIntrinsics(0, 480, 500, 500, 0, 0)


def test_scaled_keeps_normalised_coordinates():
    half = BEBOP2.scaled(428, 240)
    uv = np.array([100.0, 200.0])
    assert np.allclose(half.normalise(uv / 2), BEBOP2.normalise(uv), atol=1e-9)
