"""Thresholds of the diagnosers' tests for a stated false-alarm rate: CUSUM and chi^2(1)."""

from __future__ import annotations

import math


def cusum_threshold(shift: float, run_length: float) -> float:
    """Threshold h of a one-sided CUSUM with drift shift / 2 on N(0, 1) samples.

    Solves Siegmund's approximation of the mean run length without a change,
    ``(exp(2 k b) - 2 k b - 1) / (2 k^2) = run_length`` with k = shift / 2 and
    b = h + 1.166, for h >= 0 (bisection).

    Parameters
    ----------
    shift : float
        Designed shift of the mean, in standard deviations.
    run_length : float
        Wanted mean number of samples between false alarms.
    """
    k = shift / 2

    def arl(h):
        b = h + 1.166
        return (math.exp(2 * k * b) - 2 * k * b - 1) / (2 * k * k)

    lo, hi = 0.0, 1.0
    while arl(hi) < run_length:
        hi *= 2
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if arl(mid) < run_length else (lo, mid)
    return hi


def chi2_threshold(tail: float) -> float:
    """h with P(chi^2(1) > h) = ``tail``: P = erfc(sqrt(h / 2)), solved by bisection.

    A normalized statistic z (N(0, 1) without a fault) exceeds sqrt(h) in
    absolute value with probability ``tail``.
    """
    if not 0 < tail < 1:
        raise ValueError(f"tail must be in (0, 1), got {tail}")
    lo, hi = 0.0, 1.0
    while math.erfc(math.sqrt(hi / 2)) > tail:
        hi *= 2
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if math.erfc(math.sqrt(mid / 2)) > tail else (lo, mid)
    return hi
