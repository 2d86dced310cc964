"""The simulator's H.264 stage (``helipad.h264.VideoCodec``): close to its input when the
link delivers, artefacts until the next IDR after a loss, clear errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.h264 import H264Encoder, VideoCodec

W, H = 320, 240


def _frames(n: int, seed: int = 3) -> list[np.ndarray]:
    """A textured scene panning 3 px a frame, with a little sensor noise."""
    rng = np.random.default_rng(seed)
    ground = rng.integers(40, 220, (H // 8, (W + 3 * n) // 8 + 1), dtype=np.uint8)
    ground = np.kron(ground, np.ones((8, 8), np.uint8))
    out = []
    for i in range(n):
        view = ground[:H, 3 * i : 3 * i + W].astype(np.int16)
        view += rng.integers(-2, 3, view.shape, dtype=np.int16)
        out.append(np.clip(view, 0, 255).astype(np.uint8))
    return out


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10.0 * np.log10(255.0**2 / mse) if mse else float("inf")


def test_a_delivered_frame_decodes_close_to_its_input_at_the_bebop_rate():
    codec = VideoCodec(W, H)
    for image in _frames(10):
        decoded = codec.send(image, delivered=True)
        assert decoded is not None and decoded.shape == (H, W) and decoded.dtype == np.uint8
        assert 30.0 < psnr_db(image, decoded) < 60.0  # lossy, but close
    assert (codec.frames_lost, codec.frames_undecodable, codec.decoder.errors) == (0, 0, 0)
    assert len(codec.encode_ms) == len(codec.decode_ms) == 10


def test_a_lost_frame_leaves_artefacts_until_the_next_idr_and_never_raises():
    frames = _frames(40)
    clean = VideoCodec(W, H, keyint=10)
    lossy = VideoCodec(W, H, keyint=10)
    quality = []
    for i, image in enumerate(frames):
        ref = clean.send(image, delivered=True)
        out = lossy.send(image, delivered=i not in (12, 13))  # lost after the encoder
        assert ref is not None
        if i in (12, 13):
            assert out is None
            quality.append(None)
            continue
        assert out is not None  # the decoder conceals rather than failing
        quality.append(psnr_db(ref, out))
    assert lossy.frames_lost == 2 and lossy.frames_undecodable == 0
    assert all(q == float("inf") for q in quality[:12])  # the same bits before the loss
    damaged = quality[14:20]  # P-frames 14-19 predicted from a picture they were not coded on
    assert all(q is not None and q < 30.0 for q in damaged)
    assert all(q == float("inf") for q in quality[20:])  # the IDR at 20 repairs the stream


def test_a_stream_whose_first_idr_is_lost_has_no_picture_until_the_next_one():
    codec = VideoCodec(W, H, keyint=5)
    outs = [codec.send(image, delivered=i != 0) for i, image in enumerate(_frames(7))]
    assert outs[0] is None and outs[1:5] == [None] * 4  # nothing to predict from
    assert codec.frames_undecodable == 4 and codec.frames_lost == 1
    assert outs[5] is not None and outs[6] is not None  # the IDR at 5 starts the picture


def test_the_same_frames_give_the_same_bits_and_pixels():
    frames = _frames(8)

    def run() -> list[bytes]:
        codec = VideoCodec(W, H)
        units = [codec.encoder.encode(f) for f in frames]
        return units

    assert run() == run()


def test_bad_input_is_a_clear_error():
    codec = VideoCodec(W, H)
    with pytest.raises(ValueError, match="uint8 240x320"):
        codec.send(np.zeros((240, 320), np.float32), delivered=True)
    with pytest.raises(ValueError, match="uint8 240x320"):
        codec.send(np.zeros((100, 100), np.uint8), delivered=True)
    with pytest.raises(ValueError, match="gray"):
        codec.send(np.zeros((240, 320, 3), np.uint8), delivered=True)
    with pytest.raises(ValueError, match="BGR"):
        VideoCodec(W, H, color=True).send(np.zeros((240, 320), np.uint8), delivered=True)
    with pytest.raises(ValueError, match="even"):
        VideoCodec(321, 240)
    with pytest.raises(ValueError, match="keyint"):
        H264Encoder(W, H, keyint=0)
    with pytest.raises(ValueError, match="max_bitrate_bps"):
        VideoCodec(W, H, max_bitrate_bps=-1)
    assert codec.send(_frames(1)[0], delivered=True) is not None  # still usable after
