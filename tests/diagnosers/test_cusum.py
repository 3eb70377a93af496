"""The CUSUM threshold for a stated false-alarm rate (Siegmund's approximation)."""

import math

import pytest

from toolbox.diagnosers import cusum_threshold


def siegmund_run_length(h, shift):
    """Mean samples between false alarms of a one-sided CUSUM with threshold h."""
    k, b = shift / 2, h + 1.166
    return (math.exp(2 * k * b) - 2 * k * b - 1) / (2 * k * k)


@pytest.mark.parametrize("shift, run_length", [(1.0, 400.0), (0.5, 50.0), (2.0, 1e4), (1.0, 3.0)])
def test_the_threshold_solves_the_run_length_equation(shift, run_length):
    h = cusum_threshold(shift, run_length)
    assert h > 0
    assert siegmund_run_length(h, shift) == pytest.approx(run_length, rel=1e-12)


def test_a_run_length_met_without_a_threshold_gives_zero():
    """With h = 0 the mean run length is already 2.09 samples (shift 1): h stays at 0."""
    assert siegmund_run_length(0.0, 1.0) > 2.0
    assert cusum_threshold(1.0, 2.0) == pytest.approx(0.0, abs=1e-12)
