"""Detector on the real landing-mat frames (the heliport-landing data set), mat profile."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from helipad.detect import detect
from helipad.pad import get_profile
from tests.datasets import HELIPORT_LANDING

DATASET = HELIPORT_LANDING

pytestmark = pytest.mark.skipif(not (DATASET / "labels.csv").exists(), reason="no dataset")


def rows(kind: str) -> list[dict[str, str]]:
    with open(DATASET / "labels.csv", newline="") as f:
        return [r for r in csv.DictReader(f) if r["kind"] == kind]


def is_hit(det, row) -> bool:
    """Centre within 10 % of the H box size of its centre; >= 10 corners in the box grown 10 %."""
    x0, y0, x1, y1 = (float(row[k]) for k in ("h_xmin", "h_ymin", "h_xmax", "h_ymax"))
    size = max(x1 - x0, y1 - y0)
    if np.hypot(det.center_uv[0] - (x0 + x1) / 2, det.center_uv[1] - (y0 + y1) / 2) > 0.1 * size:
        return False
    gx, gy = 0.1 * (x1 - x0), 0.1 * (y1 - y0)
    u, v = det.corners_uv[:, 0], det.corners_uv[:, 1]
    inside = (u >= x0 - gx) & (u <= x1 + gx) & (v >= y0 - gy) & (v <= y1 + gy)
    return int(inside.sum()) >= 10


@pytest.mark.slow
def test_mat_recall_on_real_pad_frames():
    mat = get_profile("mat")
    pads = rows("pad")
    hits = [
        is_hit(d, r)
        if (d := detect(cv2.imread(str(DATASET / "images" / r["file"])), mat))
        else False
        for r in pads
    ]
    recall = sum(hits) / len(pads)
    print(f"real mat recall {sum(hits)}/{len(pads)} = {recall:.3f}")
    assert recall >= 0.95


@pytest.mark.slow
def test_no_detection_on_real_frames_without_a_pad():
    mat = get_profile("mat")
    false = [
        r["file"]
        for r in rows("none")
        if detect(cv2.imread(str(DATASET / "images" / r["file"])), mat)
    ]
    assert false == []
