import math

import numpy as np
import pytest

from helipad.stats import percentiles
from services import benchutil


def test_percentiles_match_numpy_and_are_keyed_by_q():
    rng = np.random.default_rng(3)
    x = rng.normal(10.0, 2.0, 501)
    got = percentiles(x, (50, 95, 99.9))
    assert list(got) == ["p50", "p95", "p99.9"]
    assert got["p50"] == pytest.approx(float(np.median(x)))
    assert got["p95"] == pytest.approx(float(np.percentile(x, 95)))


def test_rounding_and_no_samples():
    assert percentiles([1.0, 2.0, 4.0], (50, 95), ndigits=1) == {"p50": 2.0, "p95": 3.8}
    assert percentiles([]) == {"p50": None, "p95": None}
    printed = benchutil.percentiles([])
    assert list(printed) == ["p50", "p95"] and all(math.isnan(v) for v in printed.values())


@pytest.mark.parametrize(
    ("samples", "qs", "word"),
    [
        ([[1.0, 2.0]], (50,), "one-dimensional"),
        ([1.0, float("nan")], (50,), "finite"),
        ([1.0], (101,), "qs"),
    ],
)
def test_bad_input_is_named(samples, qs, word):
    with pytest.raises(ValueError, match=word):
        percentiles(samples, qs)
