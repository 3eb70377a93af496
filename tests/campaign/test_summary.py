import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox.campaign.figures import campaign_figures
from toolbox.campaign.summary import bootstrap_median_ci, chi_sum, summarize, to_markdown


def metrics(th1, th2, step_ms=1.0, before=1.0):
    return {
        "chi": {"th1": list(th1), "th2": list(th2)},
        "step_time_ms": {"median": step_ms, "p90": step_ms, "max": step_ms},
        "solver_failures": 0,
        "ftc": {
            "chi_before_fault": {"th1": before, "th2": 0.0},
            "detection_delay_s": None,
            "identified_gain": {},
            "true_gain": {},
        },
    }


def record(variant, gain, onset, m, state="done"):
    return {
        "run_id": f"{variant}-{gain}-{onset}",
        "variant": variant,
        "scenario": {"faults.0.gain": gain, "faults.0.start_time": onset},
        "state": state,
        "metrics": m,
    }


@pytest.fixture
def records():
    """Four scenarios; adaptive beats nominal in b and c for both angles except in the last."""
    recs = []
    scenarios = [(0.3, 5.0), (0.3, 15.0), (0.6, 5.0), (0.6, 15.0)]
    for i, (g, t) in enumerate(scenarios):
        recs.append(record("nominal", g, t, metrics([1, 4, 4], [1, 2, 2], step_ms=1.0)))
        last = i == 3
        a_th1 = [1, 5, 5] if last else [1, 2, 1 + i]  # sums 11, 6, 7, 8 (nominal: 9 + 5 = 14)
        recs.append(record("adaptive", g, t, metrics(a_th1, [1, 1, 1], step_ms=2.0)))
    recs.append(record("adaptive", 0.9, 5.0, None, state="failed"))
    return recs


def test_chi_sum_ignores_empty_intervals():
    assert chi_sum(metrics([1, 2, float("nan")], [3, 4, 5])) == 15.0


def test_summary_statistics_on_hand_made_metrics(records):
    s = summarize(records, ["nominal", "adaptive"], n_boot=500, seed=1)
    assert s["runs"] == {"total": 9, "done": 8, "failed": 1}
    assert s["intervals"] == ["a", "b", "c"]
    nominal, adaptive = s["variants"]["nominal"], s["variants"]["adaptive"]
    assert nominal["runs"] == 4 and adaptive["runs"] == 4
    assert nominal["chi_sum"]["mean"] == 14.0 and nominal["chi_sum"]["p95"] == 14.0
    sums = [1 + 2 + 1 + 3, 1 + 2 + 2 + 3, 1 + 2 + 3 + 3, 11 + 3]  # 7, 8, 9, 14
    assert adaptive["chi_sum"]["mean"] == pytest.approx(np.mean(sums))
    assert adaptive["chi_sum"]["median"] == pytest.approx(8.5)
    assert adaptive["chi_interval"]["th1"]["mean"] == pytest.approx([1, 11 / 4, 11 / 4])
    assert adaptive["metrics"]["step_time_ms.median"]["median"] == 2.0
    assert adaptive["metrics"]["ftc.detection_delay_s"]["n"] == 0

    (c,) = s["comparisons"]
    assert (c["a"], c["b"], c["n"]) == ("adaptive", "nominal", 4)
    assert c["win_fraction"] == 0.75  # the last scenario is a tie (14 vs 14)
    assert c["median_difference"] == pytest.approx(np.median([7 - 14, 8 - 14, 9 - 14, 0]))
    lo, hi = c["ci95"]
    assert lo <= c["median_difference"] <= hi and lo >= -7 and hi <= 0

    wins = s["win_fractions"]["adaptive vs nominal"]
    assert wins["th1"] == [0.0, 0.75, 0.75] and wins["th2"] == [0.0, 1.0, 1.0]
    claims = {c["claim"]: c for c in s["claims"]}
    assert claims["adaptive beats nominal in intervals b, c for every output"]["fraction"] == 0.75

    text = to_markdown(s)
    assert "| adaptive | nominal | 4 | 75 % |" in text
    assert "adaptive beats nominal in intervals b, c for every output: 75 % of 4" in text


def test_claims_with_robust_and_adaptive(records):
    extra = []
    for r in records:
        if r["variant"] == "nominal":
            robust = metrics([1, 3, 3], [1, 1.5, 1.5], step_ms=5.0, before=2.0)
            extra.append({**r, "variant": "robust", "metrics": robust, "run_id": r["run_id"] + "r"})
    s = summarize(records + extra, ["nominal", "robust", "adaptive"], n_boot=200)
    claims = {c["claim"]: c["fraction"] for c in s["claims"]}
    assert claims["robust beats nominal in intervals b, c for every output"] == 1.0
    assert claims["adaptive costs less computation than robust (median step time)"] == 1.0
    assert claims["robust is worse than nominal before the fault (chi before the onset)"] == 1.0
    # robust chi sum 11: adaptive (7, 8, 9, 14) is lowest in three of four scenarios
    assert claims["adaptive is best overall (lowest chi sum of all variants)"] == 0.75
    assert len(s["comparisons"]) == 3


def test_bootstrap_interval_is_seeded():
    d = np.random.default_rng(0).normal(size=40)
    assert bootstrap_median_ci(d, seed=5) == bootstrap_median_ci(d, seed=5)
    lo, hi = bootstrap_median_ci(d, seed=5)
    assert lo < np.median(d) < hi


def test_the_default_bootstrap_interval_is_95_percent():
    """Reference numbers, computed once: the seeded 95 % percentile interval of the median
    of these 40 normal samples is [-0.387, 0.217] (a 90 % one would be [-0.316, 0.170]).

    Bug this catches: ``level: float = 0.95`` changed to ``0.90`` in
    ``bootstrap_median_ci`` (or the tail computed as ``100 * (1 - level)``).
    """
    d = np.random.default_rng(0).normal(size=40)
    assert bootstrap_median_ci(d, seed=5) == pytest.approx([-0.387, 0.217], abs=1e-3)
    assert bootstrap_median_ci(d, seed=5, level=0.9) == pytest.approx([-0.316, 0.170], abs=1e-3)


def test_the_summary_comparison_interval_is_the_95_percent_one(records):
    s = summarize(records, ["nominal", "adaptive"], n_boot=500, seed=1)
    (c,) = s["comparisons"]
    diff = [7 - 14, 8 - 14, 9 - 14, 0]  # adaptive - nominal chi sums, scenario order
    assert c["ci95"] == bootstrap_median_ci(diff, n_boot=500, seed=1, level=0.95)
    assert c["ci95"] != bootstrap_median_ci(diff, n_boot=500, seed=1, level=0.9)


def test_figures_box_and_heat_map(records, tmp_path):
    figures = campaign_figures(records, ["nominal", "adaptive"])
    assert set(figures) == {"chi_box", "chi_heat"}
    heat = figures["chi_heat"]
    # nominal, adaptive, and adaptive - nominal (the reference's difference panel is off)
    images = [ax.images[0].get_array() for ax in heat.axes if ax.images]
    assert len(images) == 3
    assert np.allclose(images[0], 14.0)
    assert np.allclose(images[2], [[7 - 14, 9 - 14], [8 - 14, 0]])  # rows: onset, cols: gain
    figures["chi_box"].savefig(tmp_path / "box.png")


def test_heat_maps_share_one_scale_and_name_the_axes_and_what_was_averaged(records):
    heat = campaign_figures(records, ["nominal", "adaptive"])["chi_heat"]
    panels = [ax for ax in heat.axes if ax.images]
    (nominal, adaptive), diff = panels[:2], panels[2]
    assert (
        nominal.images[0].get_clim() == adaptive.images[0].get_clim() == (7.0, 14.0)
    )  # adaptive 7 to 14, nominal 14
    low, high = diff.images[0].get_clim()
    assert low == -high == -7.0  # symmetric around 0
    assert nominal.get_xlabel() == "fault: actuator effectiveness"
    assert nominal.get_ylabel() == "fault onset (s)"
    assert heat.get_suptitle().endswith("one run per cell")
    colorbars = [ax for ax in heat.axes if not ax.images and ax.get_ylabel()]
    assert len(colorbars) == 2  # one per row, not one per panel


def test_axis_labels_are_readable_with_units():
    from toolbox.campaign.figures import axis_label, tick_labels

    assert axis_label("faults.0.start_time") == "fault onset (s)"
    assert axis_label("faults.1.torque") == "fault 2: bias torque (N m)"
    assert axis_label("faults.0.joint") == "fault: locked joint"
    assert axis_label("controller.nmpc.horizon") == "prediction horizon (samples)"
    assert axis_label("something.else") == "something.else"
    assert tick_labels("faults.0.actuator", [0, 1]) == ["tau1", "tau2"]
    assert tick_labels("faults.0.gain", [0.3, 0.5]) == ["0.3", "0.5"]


def test_per_fault_lists_are_summarized_per_index_and_none_is_counted():
    """recovery_time_s and max_deviation_deg: one key per fault; None (never recovered) counted."""
    recoveries = [[1.0, 4.0], [3.0, None], [None, None], [2.0]]  # the last run has one fault
    deviations = [[5.0, 7.0], [6.0, 9.0], [20.0, None], [8.0]]
    recs = []
    for i, (rec, dev) in enumerate(zip(recoveries, deviations)):
        m = metrics([1, 2, 3], [1, 1, 1])
        m["ftc"].update({"recovery_time_s": rec, "max_deviation_deg": dev, "labels": ["x", 1]})
        recs.append(record("adaptive", 0.3, float(i), m))
    recs.append(record("adaptive", 0.5, 0.0, metrics([1, 2, 3], [1, 1, 1])))  # no fault lists
    s = summarize(recs, ["adaptive"], n_boot=50)["variants"]["adaptive"]["metrics"]

    first = s["ftc.recovery_time_s.0"]
    assert (first["n"], first["n_none"]) == (3, 1)
    assert first["median"] == 2.0 and first["mean"] == 2.0
    second = s["ftc.recovery_time_s.1"]  # the one-fault run and the run without lists: absent
    assert (second["n"], second["n_none"], second["median"]) == (1, 2, 4.0)
    assert s["ftc.max_deviation_deg.0"]["median"] == 7.0
    assert s["ftc.max_deviation_deg.0"]["n_none"] == 0
    assert s["ftc.max_deviation_deg.1"]["n"] == 2 and s["ftc.max_deviation_deg.1"]["n_none"] == 1
    assert not any(k.startswith("ftc.labels") for k in s)  # a list of non-numbers is skipped
    assert s["ftc.detection_delay_s"] == {
        "n": 0, "n_none": 5, "mean": None, "median": None, "p95": None,
    }  # fmt: skip

    text = to_markdown(summarize(recs, ["adaptive"], n_boot=50))
    assert "| ftc.recovery_time_s.0 | 2 (1 None) |" in text
    assert "| ftc.recovery_time_s.1 | 4 (2 None) |" in text
    assert "| ftc.max_deviation_deg.0 | 7 |" in text


def test_an_interval_no_run_reached_is_not_counted_as_a_loss(recwarn):
    nan = float("nan")
    recs = [record("nominal", 0.3, 5.0, metrics([1, 2, nan], [1, 2, nan]))]
    recs.append(record("adaptive", 0.3, 5.0, metrics([1, 1, nan], [1, 1, nan])))
    s = summarize(recs, ["nominal", "adaptive"], n_boot=50)
    assert s["win_fractions"]["adaptive vs nominal"]["th1"] == [0.0, 1.0, None]
    assert s["variants"]["adaptive"]["chi_interval"]["th1"]["mean"] == [1.0, 1.0, None]
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
    assert "| th1 | 0 % | 100 % | - |" in to_markdown(s)


@settings(max_examples=60, deadline=None)
@given(
    diff=st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=30),
    levels=st.lists(st.floats(0.05, 0.99), min_size=2, max_size=2, unique=True),
    seed=st.integers(0, 2**16),
)
def test_the_bootstrap_interval_widens_with_the_level(diff, levels, seed):
    """Same seed, same resamples: a higher level's interval contains the lower one's."""
    low, high = sorted(levels)
    lo_a, hi_a = bootstrap_median_ci(diff, n_boot=200, seed=seed, level=low)
    lo_b, hi_b = bootstrap_median_ci(diff, n_boot=200, seed=seed, level=high)
    assert lo_b <= lo_a <= hi_a <= hi_b


def test_runs_with_a_tool_path_are_compared_on_the_tool_error_after_the_fault(records):
    """Adaptive's tool error after the onset is lower in three scenarios of four; a lock
    counts among the detections."""
    for i, r in enumerate(records):
        if r["metrics"] is None:
            continue
        after = 10.0 if r["variant"] == "nominal" else [2.0, 3.0, 4.0, 12.0][i // 2]
        r["metrics"]["tool"] = {"rms_mm": 99.0, "after": {"rms_mm": after, "max_mm": after}}
        r["metrics"]["ftc"].update(
            isolated=r["variant"] == "adaptive",
            false_alarms=0,
            false_alarms_before_onset=0,
            per_fault=[
                {
                    "actuator": None,
                    "joint": 1,
                    "detected": r["variant"] == "adaptive",
                    "detection_delay_s": 0.07 if r["variant"] == "adaptive" else None,
                    "gain_settling_s": None,
                }
            ],
        )
    s = summarize(records, ["nominal", "adaptive"], n_boot=500, seed=1)
    (tool,) = s["tool_comparisons"]
    assert (tool["a"], tool["b"], tool["n"]) == ("adaptive", "nominal", 4)
    assert tool["win_fraction"] == 0.75
    assert tool["median_difference"] == pytest.approx(np.median([-8.0, -7.0, -6.0, 2.0]))
    assert s["variants"]["adaptive"]["diagnosis"]["detected"]["rate"] == 1.0
    assert s["variants"]["nominal"]["diagnosis"]["detected"]["rate"] == 0.0
    assert "tool's RMS position error after the first fault" in to_markdown(s)


def test_runs_without_a_tool_path_have_no_tool_comparison(records):
    assert "tool_comparisons" not in summarize(records, ["nominal", "adaptive"], n_boot=50)


def test_runs_csv_has_the_tool_columns_only_when_a_run_has_a_tool_path(records):
    from toolbox.campaign.table import rows

    columns, _ = rows(records)
    assert not any(c.startswith("tool.") for c in columns)
    records[0]["metrics"]["tool"] = {"rms_mm": 3.0, "after": {"rms_mm": 4.0, "max_mm": 6.0}}
    columns, table = rows(records)
    assert columns[-3:] == ["tool.rms_mm", "tool.after.rms_mm", "tool.after.max_mm"]
    assert table[0]["tool.after.rms_mm"] == 4.0 and table[1]["tool.after.rms_mm"] is None
