"""Tracking and timing metrics of a closed-loop run (SPEC section 7)."""

from __future__ import annotations

import numpy as np


def interval_bounds(step_samples, n_samples: int, shift: int) -> list[tuple[int, int]]:
    """Sample ranges [start, stop) of the scoring intervals.

    Interval i runs from ``step_samples[i] - shift + 1`` (0 for the first) to
    the next interval's start, so that the ``shift``-sample anticipation of a
    step (the prediction horizon) counts with the step; the last ends at
    ``n_samples``. Intervals beyond a short run are empty.
    """
    starts = [0] + [min(n_samples, max(0, int(b) - shift + 1)) for b in step_samples[1:]]
    stops = starts[1:] + [n_samples]
    return list(zip(starts, stops))


def chi(errors: np.ndarray, bounds: list[tuple[int, int]]) -> np.ndarray:
    """Sum of squared errors (rad^2) per interval and output, shape (n_intervals, n_y).

    An empty interval (past the end of a short run) gives nan.
    """
    nan = np.full(errors.shape[1], np.nan)
    return np.array([np.sum(errors[a:b] ** 2, axis=0) if b > a else nan for a, b in bounds])


def time_stats_ms(seconds: np.ndarray) -> dict[str, float]:
    """Median, 90th percentile and maximum of durations in s, reported in ms."""
    ms = np.asarray(seconds, float) * 1e3
    if ms.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(ms)),
        "p90": float(np.percentile(ms, 90)),
        "max": float(np.max(ms)),
    }
