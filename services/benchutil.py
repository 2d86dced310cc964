"""Shared pieces of the ``helipad bench`` modules: timing and percentile summaries."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from numpy.typing import ArrayLike

from helipad import stats


def time_calls_ms(fn: Callable[[], object], iterations: int, warmup: int = 10) -> list[float]:
    """Wall time of ``iterations`` calls of ``fn`` in milliseconds, after ``warmup`` calls."""
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    for _ in range(warmup):
        fn()
    clock = time.perf_counter_ns
    out = []
    for _ in range(iterations):
        t0 = clock()
        fn()
        out.append((clock() - t0) / 1e6)
    return out


def timed_ms(fn: Callable[..., Any], *args: Any) -> tuple[Any, float, float]:
    """``fn(*args)``, its wall time and its calling thread's CPU time, in milliseconds.

    CPU time stays steady when other processes share the cores; wall time is what a
    caller waits.
    """
    w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
    out = fn(*args)
    c1, w1 = time.thread_time_ns(), time.perf_counter_ns()
    return out, (w1 - w0) / 1e6, (c1 - c0) / 1e6


def percentiles(samples: ArrayLike, qs: Sequence[int] = (50, 95)) -> dict[str, float]:
    """``{"p50": ..., "p95": ...}`` of ``samples`` for a printed table: NaN when there are none."""
    return stats.percentiles(samples, qs, empty=float("nan"))


def median_p95(name: str, samples: ArrayLike) -> dict[str, float]:
    """``{name}_median`` and ``{name}_p95`` of ``samples`` (NaN when there are none)."""
    p50, p95 = percentiles(samples).values()
    return {f"{name}_median": p50, f"{name}_p95": p95}
