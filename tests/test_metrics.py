import numpy as np
import pytest

from toolbox.metrics import chi, interval_bounds, time_stats_ms
from toolbox.references import StepReference


def test_reference_sampling_and_step_samples():
    ref = StepReference(times=(0.0, 10.0), angles_deg=((10.0, 20.0), (-10.0, 5.0)))
    values = ref.sample(np.array([0.0, 9.99, 10.0, 12.0]))
    np.testing.assert_allclose(np.rad2deg(values), [[10, 20], [10, 20], [-10, 5], [-10, 5]])
    # 10 s is not a whole number of 15 ms samples: the step lands on the next sample
    assert ref.step_samples(0.015).tolist() == [0, 667]
    assert np.rad2deg(ref.sample(np.array([666 * 0.015, 667 * 0.015]))).tolist() == [
        [10.0, 20.0],
        [-10.0, 5.0],
    ]


def test_paper_interval_bounds_are_contiguous_and_shifted():
    bounds = interval_bounds([0, 667, 1334, 2000], 2667, shift=15)
    assert bounds == [(0, 653), (653, 1320), (1320, 1986), (1986, 2667)]
    # interval (b) starts at 10 s - (N - 1) Ts, rounded to the sample grid
    assert 653 * 0.015 == pytest.approx(10.0 - 14 * 0.015, abs=0.015)


def test_chi_sums_squared_errors_and_marks_empty_intervals():
    errors = np.array([[1.0, 0.0], [2.0, 1.0], [0.5, 0.5]])
    np.testing.assert_allclose(chi(errors, [(0, 2), (2, 3)]), [[5.0, 1.0], [0.25, 0.25]])
    assert np.isnan(chi(errors, [(3, 3)])).all()


def test_time_stats():
    stats = time_stats_ms(np.array([0.001, 0.002, 0.003]))
    assert stats["median"] == pytest.approx(2.0) and stats["max"] == pytest.approx(3.0)
