"""Percentile summaries of samples (timings, errors), one definition for library and tools."""

from __future__ import annotations

from collections.abc import Sequence
from typing import overload

import numpy as np
from numpy.typing import ArrayLike


@overload
def percentiles(
    samples: ArrayLike, qs: Sequence[float] = ..., *, ndigits: int | None = ..., empty: None = ...
) -> dict[str, float | None]: ...
@overload
def percentiles(
    samples: ArrayLike, qs: Sequence[float] = ..., *, ndigits: int | None = ..., empty: float
) -> dict[str, float]: ...
def percentiles(
    samples: ArrayLike,
    qs: Sequence[float] = (50, 95),
    *,
    ndigits: int | None = None,
    empty: float | None = None,
) -> dict[str, float | None] | dict[str, float]:
    """``{"p50": ..., "p95": ...}`` of ``samples`` (linear interpolation, as ``np.percentile``).

    Parameters
    ----------
    samples : array_like, (N,)
        Finite values.
    qs : sequence of float
        Percentiles in [0, 100]; the key of ``q`` is ``f"p{q:g}"`` (``p50``, ``p99.9``).
    ndigits : int, optional
        Round each result to this many decimals.
    empty : float or None
        Every percentile of no samples at all: None (JSON's null) by default, NaN for a
        printed table.

    Raises
    ------
    ValueError
        For samples that are not one-dimensional or not finite, or a ``q`` outside [0, 100].
    """
    arr = np.asarray(samples, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"samples: must be one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("samples: must be finite")
    if not all(0 <= q <= 100 for q in qs):
        raise ValueError(f"qs: must be in [0, 100], got {list(qs)}")
    keys = [f"p{q:g}" for q in qs]
    if arr.size == 0:
        return {k: empty for k in keys}
    values = [float(v) for v in np.percentile(arr, list(qs))] if qs else []
    if ndigits is not None:
        values = [round(v, ndigits) for v in values]
    return dict(zip(keys, values, strict=True))
