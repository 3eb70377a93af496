import numpy as np
import pytest

from toolbox.metrics import chi, interval_bounds, step_metrics, time_stats_ms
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


def first_order_profile(tau=0.5, dt=0.001, seg=5.0, steps=(1.0, -2.0)):
    """Outputs that follow each reference step as 1 - exp(-t / tau) from the previous value."""
    n_seg = int(round(seg / dt))
    t = np.arange(len(steps) * n_seg) * dt
    refs, outs, previous = [], [], 0.0
    for size in steps:
        local = np.arange(n_seg) * dt
        refs.append(np.full(n_seg, previous + size))
        outs.append(previous + size * (1 - np.exp(-local / tau)))
        previous += size
    starts = [i * n_seg for i in range(len(steps))]
    return t, np.concatenate(outs)[:, None], np.concatenate(refs)[:, None], starts


def test_step_metrics_of_a_first_order_response():
    tau, dt = 0.5, 0.001
    t, y, r, starts = first_order_profile(tau, dt)
    table = step_metrics(t, y, r, starts, labels=["th1"])
    assert list(table) == ["th1"] and len(table["th1"]) == 2
    for row in table["th1"]:  # the upward and the downward step alike
        assert row["rise_time"] == pytest.approx(tau * np.log(9), abs=2 * dt)
        assert row["settling_time"] == pytest.approx(tau * np.log(50), abs=2 * dt)
        assert row["overshoot_pct"] == 0.0


def test_step_metrics_overshoot_of_a_second_order_response():
    zeta, wn, dt = 0.3, 4.0, 0.001
    t = np.arange(0, 8, dt)
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arccos(zeta)
    y = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / np.sqrt(1 - zeta**2)
    size = np.deg2rad(30.0)
    row = step_metrics(t, (size * y)[:, None], np.full((len(t), 1), size), [0])["y0"][0]
    expected = 100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    assert row["overshoot_pct"] == pytest.approx(expected, rel=1e-3)


def test_step_metrics_degenerate_cases_give_nans_without_warnings():
    import warnings

    t, y, r, starts = first_order_profile(steps=(1.0, 0.0))
    y = np.column_stack([y[:, 0], np.zeros(len(t))])  # second output never moves
    r = np.column_stack([r[:, 0], np.full(len(t), 0.5)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        table = step_metrics(t, y, r, starts + [len(t) - 1, len(t) + 10])
    zero_step, never_reaches = table["y0"][1], table["y1"][0]
    assert all(np.isnan(v) for v in zero_step.values())
    assert np.isnan(never_reaches["rise_time"]) and np.isnan(never_reaches["settling_time"])
    assert never_reaches["overshoot_pct"] == 0.0
    assert len(table["y0"]) == 4  # one segment of 1 sample and one past the end: NaNs
    for row in table["y0"][2:]:
        assert all(np.isnan(v) for v in row.values())


def test_diagnostic_counts_sum_the_counting_diagnostics():
    from toolbox.metrics import diagnostic_counts

    stats = {"deadline_missed": np.array([0, 1, 1, 0]), "non_finite": np.array([0, 0, 2, 0])}
    assert diagnostic_counts(stats) == {"deadline_missed": 2, "non_finite": 2}
    assert diagnostic_counts({"success": np.ones(3, bool)}) == {
        "deadline_missed": 0,
        "non_finite": 0,
    }


def test_the_metrics_block_is_validated_and_sets_the_recovery_band():
    from toolbox.config import ExperimentConfig
    from toolbox.config_loader import ConfigError

    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict({"metrics": {"recovery_band_deg": 0.0}})
    assert err.value.path == "metrics.recovery_band_deg"
    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict({"metrics": {"recovery_band": 2.0}})
    assert "metrics.recovery_band" in str(err.value)
    plain = ExperimentConfig.from_dict({})
    assert "metrics" not in plain.to_dict()  # configs without it dump as before
    scored = ExperimentConfig.from_dict({"metrics": {"recovery_band_deg": 2.5}})
    assert scored.to_dict()["metrics"] == {"recovery_band_deg": 2.5}
    assert ExperimentConfig.from_dict(scored.to_dict()) == scored


def test_tracking_metrics_per_segment():
    """An empty segment is nan in every column, without numpy's empty-mean warning."""
    import warnings

    from toolbox.metrics import tracking_metrics

    errors = np.deg2rad(np.array([[1.0, 0.0], [3.0, 0.0], [-4.0, 1.0], [0.0, 0.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning per empty segment would flood a campaign
        table = tracking_metrics(errors, [(0, 2), (2, 4), (4, 4)], 0.5, 2.0, ["a", "b"])
    np.testing.assert_allclose(table["a"]["rms_deg"][:2], [np.sqrt(5.0), np.sqrt(8.0)])
    assert table["a"]["max_deg"][:2] == pytest.approx([3.0, 4.0])
    assert table["a"]["outside_band_s"][:2] == [0.5, 0.5]
    assert table["b"]["outside_band_s"][:2] == [0.0, 0.0]
    assert all(np.isnan(v[2]) for v in table["a"].values())  # an empty segment
    on_band = tracking_metrics(np.deg2rad([[2.0], [-2.0], [2.5]]), [(0, 3)], 0.5, 2.0, ["a"])
    assert on_band["a"]["outside_band_s"] == [0.5]  # exactly on the band is inside it


def test_chi_and_tracking_follow_the_segments_of_every_reference():
    from toolbox.config import ExperimentConfig
    from toolbox.experiment import run_experiment

    for reference, n_segments in (
        ({"type": "waypoints", "times": [0.0, 0.15, 0.3],
          "angles_deg": [[0, 0], [5, -5], [0, 0]]}, 3),
        ({"type": "sine", "amplitude_deg": [5, 5], "frequency_hz": [5.0, 2.5], "offset_deg": [0, 0],
          "phase_deg": [0, 0]}, 2),
    ):  # fmt: skip
        config = ExperimentConfig.from_dict(
            {
                "duration": 0.45,
                "reference": reference,
                "controller": {"optimizer": "sqp", "sqp": {"compile": False},
                               "nmpc": {"horizon": 4, "control_horizon": 2}},
            }
        )  # fmt: skip
        result = run_experiment(config)
        metrics = result.metrics()
        assert len(metrics["chi"]["th1"]) == n_segments
        assert len(metrics["tracking"]["th1"]["rms_deg"]) == n_segments
        errors = result.references - result.outputs
        total = np.sum(errors[:, 0] ** 2)
        assert sum(metrics["chi"]["th1"]) == pytest.approx(total)  # the segments cover the run


def test_time_stats_percentiles_and_an_empty_run():
    stats = time_stats_ms(np.arange(1, 101) * 1e-3)  # 1 ... 100 ms
    assert stats == pytest.approx({"median": 50.5, "p90": 90.1, "p99": 99.01, "max": 100.0})
    empty = time_stats_ms(np.array([]))
    assert sorted(empty) == ["max", "median", "p90", "p99"]
    assert all(np.isnan(v) for v in empty.values())


def short_steps():
    """Steps at samples 0 and 3 of 7 (1 s apart); the second segment, [4, 7), has 3 samples."""
    t = np.arange(7.0)
    r = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0])[:, None]
    y = np.array([0.0, 0.95, 1.0, 1.0, 1.95, 2.0, 2.0])[:, None]
    return t, y, r


def test_step_metrics_defaults_score_segments_of_three_samples_without_shift():
    t, y, r = short_steps()
    table = step_metrics(t, y, r, [0, 3])["y0"]
    assert table == step_metrics(t, y, r, [0, 3], shift=0, min_samples=3)["y0"]
    assert np.isfinite(table[1]["rise_time"])  # 3 samples: scored
    assert np.isnan(step_metrics(t, y, r, [0, 3], min_samples=4)["y0"][1]["rise_time"])
    # shift 1 starts the segment at the step sample itself: another segment, other numbers
    assert step_metrics(t, y, r, [0, 3], shift=1)["y0"] != table


def test_step_metrics_short_segments_and_steps_at_the_end_give_nan_rows():
    t, y, r = short_steps()
    for steps in ([0, 4], [0, 7]):  # a 2-sample segment [5, 7); a step on sample n = 7
        row = step_metrics(t, y, r, steps)["y0"][1]
        assert sorted(row) == ["overshoot_pct", "rise_time", "settling_time"]
        assert all(np.isnan(v) for v in row.values()), (steps, row)
    # a step on sample n whose segment, anticipated by the shift, still has 4 samples
    row = step_metrics(t, y, r, [0, 7], shift=5)["y0"][1]
    assert all(np.isnan(v) for v in row.values())


def test_metrics_settings_accept_a_band_below_one_degree_and_name_a_bad_one():
    from toolbox.config_loader import ConfigError
    from toolbox.metrics import MetricsSettings

    assert MetricsSettings(recovery_band_deg=0.5).recovery_band_deg == 0.5
    with pytest.raises(ConfigError, match=r"recovery_band_deg: must be > 0 deg, got -1"):
        MetricsSettings(recovery_band_deg=-1)


def test_step_metrics_score_every_output_of_every_interval():
    """A short segment, a zero step or a response that never reaches 90 % on one output
    leaves the other outputs scored."""
    t = np.arange(8.0)
    r = np.column_stack([np.full(8, 1.0), [0, 1, 1, 1, 1, 1, 1, 1], [1, 2, 2, 2, 2, 2, 2, 2]])
    y = np.column_stack(
        [np.full(8, 1.0), [0, 0, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2], [2, 1, 1.5, 2, 2, 2, 2, 2]]
    )  # a never steps; c stops at 20 % of its step; b starts away from its reference
    table = step_metrics(t, y, r, [0, 1], labels=["a", "c", "b"])
    assert len(table["a"]) == len(table["b"]) == len(table["c"]) == 2
    # interval 0 has 2 samples: NaN for all; interval 1: a zero step for a, c never rises
    assert np.isnan(table["b"][0]["rise_time"]) and np.isnan(table["a"][1]["rise_time"])
    assert table["c"][1]["overshoot_pct"] == 0.0
    # b's step is from references[0] = 1 to 2 (not from its first output, 2)
    assert np.isfinite(table["b"][1]["rise_time"])


def test_step_metrics_a_step_at_sample_0_starts_from_the_first_output():
    import control

    t, y, r = short_steps()
    row = step_metrics(t, y, r, [0, 3])["y0"][0]
    info = control.step_info(y[:4, 0] - y[0, 0], T=t[:4], yfinal=r[0, 0] - y[0, 0])
    assert row["rise_time"] == info["RiseTime"] and row["overshoot_pct"] == info["Overshoot"]


def test_interval_bounds_of_steps_anticipated_past_the_start():
    assert interval_bounds([0, 3], 10, shift=5) == [(0, 0), (0, 10)]


def test_step_metrics_a_response_exactly_at_90_percent_has_risen():
    t = np.arange(6.0)
    r = np.full((6, 1), -1.0)
    y = np.array([0.0, -0.5, -0.9, -0.9, -0.9, -0.9])[:, None]  # a step of -1 from 0
    row = step_metrics(t, y, r, [0])["y0"][0]
    assert np.isfinite(row["rise_time"])
