import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox.campaign.figures import campaign_figures
from toolbox.campaign.summary import (
    beats_later,
    bootstrap_median_ci,
    bootstrap_rate_ci,
    chi_sum,
    claims,
    compare,
    diagnosis_rates,
    paired,
    stats,
    summarize,
    to_markdown,
    win_table,
)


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


def test_identified_gains_one_panel_per_adaptive_variant_one_colour_per_actuator():
    """Five adaptive variants: two rows of panels (four in a row), the unused one hidden,
    the actuators told apart by colour in one figure legend."""
    recs = []
    for k in range(5):
        for gain in (0.4, 0.8):
            m = metrics([1, 1, 1], [1, 1, 1])
            m["ftc"].update(identified_gain={"0": gain + 0.01 * k, "1": 1.0},
                            true_gain={"0": gain, "1": 1.0})  # fmt: skip
            recs.append(record(f"setting{k}", gain, 5.0, m))
    recs.append(record("nominal", 0.4, 5.0, metrics([1, 1, 1], [1, 1, 1])))  # no gains
    fig = campaign_figures(recs, ["nominal", *(f"setting{k}" for k in range(5))])["identified_gain"]
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == [f"setting{k}" for k in range(5)]
    assert len(fig.axes) == 8  # 2 x 4, three hidden
    offsets = shown[4].collections[0].get_offsets()  # setting4, tau1: (true, identified)
    assert np.allclose(offsets, [[0.4, 0.44], [0.8, 0.84]])
    colours = {tuple(c.get_facecolor()[0]) for ax in shown for c in ax.collections}
    assert len(colours) == 2  # tau1 and tau2, the same in every panel
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["tau1", "tau2"]
    # each column's lowest panel names the x axis: setting4 (row 2), settings 1-3 (row 1)
    label = "true gain at the end"
    assert [ax.get_xlabel() for ax in shown] == ["", label, label, label, label]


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


def test_stats_p95_is_the_95th_percentile_and_none_is_counted_apart():
    s = stats([*range(101), None, float("nan")])
    assert s == {"n": 101, "n_none": 1, "mean": 50.0, "median": 50.0, "p95": 95.0}


def spread_records(n=14):
    """n scenarios where adaptive - nominal chi sums spread (the interval depends on the seed)."""
    rng = np.random.default_rng(3)
    recs = []
    for i in range(n):
        recs.append(record("nominal", 0.3, float(i), metrics([1, 4, 4], [1, 2, 2])))
        th1 = [1, 2, float(rng.uniform(0, 8))]
        recs.append(record("adaptive", 0.3, float(i), metrics(th1, [1, 1, 1])))
    return recs


def test_the_default_summary_is_2000_resamples_seeded_0():
    """docs/campaigns.md: the intervals are from 2000 resamples, seeded; a summary
    recomputed from the stored runs is the same summary (on these data the intervals
    depend on the seed)."""
    recs = spread_records()
    default = summarize(recs, ["nominal", "adaptive"])
    assert default == summarize(recs, ["nominal", "adaptive"], n_boot=2000, seed=0)
    assert compare(recs, "adaptive", "nominal") == default["comparisons"][0]
    d = np.random.default_rng(0).normal(size=40)
    assert bootstrap_median_ci(d) == bootstrap_median_ci(d, n_boot=2000, seed=0)
    flags = [True] * 7 + [False] * 143
    assert bootstrap_rate_ci(flags) == bootstrap_rate_ci(flags, n_boot=2000, seed=0)
    runs = DIAGNOSED * 10
    assert diagnosis_rates(runs) == diagnosis_rates(runs, n_boot=2000, seed=0)


def test_the_comparison_interval_uses_the_summary_seed():
    recs = spread_records()
    a = summarize(recs, ["nominal", "adaptive"], n_boot=300, seed=3)["comparisons"][0]
    assert a == compare(recs, "adaptive", "nominal", n_boot=300, seed=3)
    diff = [chi_sum(ma) - chi_sum(mb) for ma, mb in paired(recs, "adaptive", "nominal")]
    assert a["ci95"] == bootstrap_median_ci(diff, n_boot=300, seed=3)
    other = compare(recs, "adaptive", "nominal", n_boot=300, seed=4)
    assert other["ci95"] != a["ci95"]  # the seed matters on these data


def test_a_scenario_missing_one_variant_is_left_out_of_the_pairs(records):
    """A failed adaptive run (no metrics) and a scenario only nominal ran: not paired."""
    recs = [*records, record("nominal", 0.9, 15.0, metrics([1, 1, 1], [1, 1, 1]))]
    recs.append(record("adaptive", 0.9, 15.0, None, state="failed"))
    recs.append(record("robust", 0.3, 5.0, metrics([0, 0, 0], [0, 0, 0])))  # not compared
    pairs = paired(recs, "adaptive", "nominal")
    assert len(pairs) == 4 and all(ma["chi"]["th2"] == [1, 1, 1] for ma, _ in pairs)
    c = compare(recs, "adaptive", "nominal", n_boot=50)
    assert (c["n"], c["win_fraction"]) == (4, 0.75)


def test_a_comparison_without_pairs_has_no_fraction_difference_or_interval(records):
    c = compare(records, "adaptive", "robust", n_boot=50)
    assert c == {
        "a": "adaptive", "b": "robust", "n": 0,
        "win_fraction": None, "median_difference": None, "ci95": [None, None],
    }  # fmt: skip


def test_an_interval_one_variant_did_not_reach_is_not_counted():
    """Per interval, only the scenarios where both chi values are finite count."""
    nan = float("nan")
    recs = [record("nominal", 0.3, 5.0, metrics([1, 2, 3], [1, 2, 3]))]
    recs.append(record("adaptive", 0.3, 5.0, metrics([1, 1, nan], [1, 1, 1])))
    recs.append(record("nominal", 0.6, 5.0, metrics([1, 2, nan], [1, 2, 3])))
    recs.append(record("adaptive", 0.6, 5.0, metrics([1, 3, 1], [1, 1, 1])))
    wins = win_table(recs, "adaptive", "nominal")
    assert wins == {"th1": [0.0, 0.5, None], "th2": [0.0, 1.0, 1.0]}


def test_beating_means_lower_chi_in_each_later_interval_of_each_output():
    a = metrics([1, 3, 1], [1, 1, 3])  # a's b vs b's b, a's c vs b's c, never across
    b = metrics([1, 5, 2], [1, 2, 4])
    assert beats_later(a, b)
    assert not beats_later(a, metrics([1, 5, 1], [1, 2, 4]))  # a tie is not a win
    assert not beats_later(a, metrics([0, 5, 2], [0, 2, 2.5]))  # c of th2 is lost


def test_claims_name_nominal_as_reference_wherever_it_is_listed(records):
    claims = [c["claim"] for c in summarize(records, ["adaptive", "nominal"], n_boot=20)["claims"]]
    assert claims == ["adaptive beats nominal in intervals b, c for every output"]
    s = summarize(records, ["adaptive", "nominal"], n_boot=20)
    assert list(s["win_fractions"]) == ["adaptive vs nominal"]


def test_without_nominal_the_first_variant_is_the_reference(records):
    """Exactly adaptive and robust: the reference is the first listed, and both of the
    adaptive-robust claims are made; a claim no scenario tests has no fraction."""
    recs = [{**r, "variant": "robust"} if r["variant"] == "nominal" else r for r in records]
    s = summarize(recs, ["robust", "adaptive"], n_boot=20)
    assert list(s["win_fractions"]) == ["adaptive vs robust"]
    claims = {c["claim"]: (c["n"], c["fraction"]) for c in s["claims"]}
    assert claims == {
        "adaptive beats robust in intervals b, c for every output": (4, 0.75),
        "adaptive is best overall (lowest chi sum of all variants)": (4, 0.75),
        "adaptive costs less computation than robust (median step time)": (4, 0.0),
    }
    none = claims_of(records, ["nominal", "robust"])
    assert none["robust is worse than nominal before the fault (chi before the onset)"] == (0, None)


def claims_of(records, variants):
    return {c["claim"]: (c["n"], c["fraction"]) for c in claims(records, variants)}


def test_ties_in_step_time_or_chi_before_the_fault_are_not_claimed(records):
    """Equal median step times: adaptive does not cost less; equal chi before the onset:
    robust is not worse."""
    extra = []
    for r in records:
        if r["variant"] == "nominal":
            robust = metrics([1, 3, 3], [1, 1.5, 1.5], step_ms=2.0, before=1.0)
            extra.append({**r, "variant": "robust", "metrics": robust, "run_id": r["run_id"] + "r"})
    got = claims_of(records + extra, ["nominal", "robust", "adaptive"])
    assert got["adaptive costs less computation than robust (median step time)"] == (4, 0.0)
    assert got["robust is worse than nominal before the fault (chi before the onset)"] == (4, 0.0)


def test_intervals_past_the_alphabet_are_numbered():
    recs = [record("nominal", 0.3, 5.0, metrics(range(28), range(28)))]
    names = summarize(recs, ["nominal"], n_boot=20)["intervals"]
    assert names[:2] == ["a", "b"] and names[25:] == ["z", "26", "27"]


def ftc_of(isolated, false_alarms, before, *faults):
    """An ftc metrics entry of a run with a diagnoser; faults: (actuator, detected,
    detection delay s, gain settling s)."""
    keys = ("actuator", "detected", "detection_delay_s", "gain_settling_s")
    return {
        "isolated": isolated,
        "false_alarms": false_alarms,
        "false_alarms_before_onset": before,
        "per_fault": [dict(zip(keys, f)) for f in faults],
    }


DIAGNOSED = [
    {"ftc": ftc_of(True, 0, 0, (0, True, 0.4, 0.8), (None, False, None, None))},
    {"ftc": ftc_of(False, 2, 1, (1, True, 0.6, 1.0))},  # settles at exactly 1 s: in time
    {"ftc": ftc_of(None, 1, 0, (None, True, 0.1, None))},  # a sensor fault only
    {"ftc": ftc_of(False, 0, 0, (0, False, None, None), (1, True, 0.2, 1.5))},
    {"ftc": {"chi_before_fault": {}}},  # a run without a diagnoser: not counted
]


def test_diagnosis_rates_count_runs_and_actuator_faults():
    rates = diagnosis_rates(DIAGNOSED, n_boot=100, seed=1)
    delays = ("detection_delay_s", "sensor_detection_delay_s")
    got = {k: (v["n"], v["rate"]) for k, v in rates.items() if k not in delays}
    assert got == {
        "isolated": (3, 1 / 3),  # None (no actuator fault) is not counted
        "detected": (4, 0.75),  # the sensor faults are not counted
        "false_alarm_runs": (4, 0.5),
        "alarm_before_onset_runs": (4, 0.25),
        "identified_1s": (4, 0.5),
        "sensor_detected": (0, None),  # no fault names a sensor
        "false_sensor_alarm_runs": (0, None),
    }
    delay = rates["detection_delay_s"]
    assert (delay["n"], delay["n_none"], delay["median"]) == (3, 1, 0.4)


def test_diagnosis_rates_of_sensor_faults():
    runs = [
        {"ftc": {**ftc_of(True, 0, 0), "false_sensor_alarms": 0}},
        {"ftc": {**ftc_of(False, 1, 0), "false_sensor_alarms": 1}},
        {"ftc": {**ftc_of(False, 0, 0), "false_sensor_alarms": 0}},
    ]
    runs[0]["ftc"]["per_fault"] = [
        {"sensor": 1, "actuator": None, "detected": True, "detection_delay_s": 0.2}
    ]
    runs[1]["ftc"]["per_fault"] = [
        {"sensor": None, "actuator": 0, "detected": True, "detection_delay_s": 0.1,
         "gain_settling_s": None}
    ]  # fmt: skip
    runs[2]["ftc"]["per_fault"] = [
        {"sensor": 0, "actuator": None, "detected": False, "detection_delay_s": None}
    ]
    rates = diagnosis_rates(runs, n_boot=50, seed=0)
    assert (rates["sensor_detected"]["n"], rates["sensor_detected"]["rate"]) == (2, 0.5)
    delay = rates["sensor_detection_delay_s"]
    assert (delay["n"], delay["n_none"], delay["median"]) == (1, 1, 0.2)
    assert rates["false_sensor_alarm_runs"]["rate"] == pytest.approx(1 / 3)
    assert rates["detected"]["n"] == 1  # the actuator fault only


def test_diagnosis_intervals_are_the_seeded_bootstrap_of_each_rate():
    runs = DIAGNOSED * 10  # 40 runs: the intervals depend on the seed
    rates = diagnosis_rates(runs, n_boot=200, seed=7)
    assert rates == diagnosis_rates(runs, n_boot=200, seed=7)
    flags = {
        "isolated": [True, False, None, False],
        "detected": [True, True, False, True],
        "false_alarm_runs": [False, True, True, False],
        "alarm_before_onset_runs": [False, True, False, False],
        "identified_1s": [True, True, False, False],
    }
    for key, f in flags.items():
        assert rates[key] == bootstrap_rate_ci(f * 10, n_boot=200, seed=7), key
    records = [
        record("adaptive", 0.3, float(i), {**metrics([1], [1]), **m}) for i, m in enumerate(runs)
    ]
    s = summarize(records, ["adaptive"], n_boot=200, seed=7)
    assert s["variants"]["adaptive"]["diagnosis"] == rates


def test_the_rate_interval_is_the_95_percent_percentile_bootstrap():
    """Reference numbers, computed once: 13 of 60 (0.217, binomial standard error 0.053),
    the 2.5th and 97.5th percentiles of 400 resampled rates, linearly interpolated."""
    flags = [True] * 13 + [False] * 47 + [None] * 3
    ci = bootstrap_rate_ci(flags, n_boot=400, seed=4)
    assert (ci["n"], ci["rate"]) == (60, 13 / 60)
    assert ci["ci95"] == pytest.approx([0.132917, 0.317083], abs=1e-5)
    lo, hi = bootstrap_rate_ci(flags, n_boot=400, seed=4, level=0.9)["ci95"]
    assert ci["ci95"][0] < lo < hi < ci["ci95"][1]
    assert bootstrap_rate_ci([None, None]) == {"n": 0, "rate": None, "ci95": [None, None]}
    assert bootstrap_rate_ci([True] * 5)["ci95"] == [1.0, 1.0]


def test_summary_md_of_a_small_campaign():
    """The whole summary.md of two scenarios: a variant whose runs all failed (listed
    first, without chi tables, empty metric cells, comparisons and claims without
    pairs), large numbers in exponent form and None counts."""
    recs = []
    for i, g in enumerate([0.3, 0.6]):
        n = metrics([1, 4, 4], [1, 2, 2])
        n["solver_failures"] = 10000 if i == 0 else 12345
        n["step_time_ms"]["max"] = 1e4
        recs.append(record("nominal", g, 5.0, n))
        a = metrics([1, 2, 3 + i], [1, 1, 1], step_ms=2.0)
        a["ftc"]["recovery_time_s"] = [0.5 + i, None]
        recs.append(record("adaptive", g, 5.0, a))
        recs.append(record("robust", g, 5.0, None, state="failed"))
    s = summarize(recs, ["robust", "nominal", "adaptive"], n_boot=100, seed=2)
    assert to_markdown(s) == SMALL_SUMMARY_MD


SMALL_SUMMARY_MD = """\
# Campaign summary

Runs: 6 total, 4 done, 2 failed.

## chi summed over intervals and outputs (rad^2)

| variant | runs | mean | median | p95 |
|---|---|---|---|---|
| robust | 0 | - | - | - |
| nominal | 2 | 14 | 14 | 14 |
| adaptive | 2 | 9.5 | 9.5 | 9.95 |

## chi per interval, mean over scenarios (rad^2)

| variant | th1 (a) | th2 (a) | th1 (b) | th2 (b) | th1 (c) | th2 (c) |
|---|---|---|---|---|---|---|
| nominal | 1 | 1 | 4 | 2 | 4 | 2 |
| adaptive | 1 | 1 | 2 | 1 | 3.5 | 1 |

## chi per interval, median over scenarios (rad^2)

| variant | th1 (a) | th2 (a) | th1 (b) | th2 (b) | th1 (c) | th2 (c) |
|---|---|---|---|---|---|---|
| nominal | 1 | 1 | 4 | 2 | 4 | 2 |
| adaptive | 1 | 1 | 2 | 1 | 3.5 | 1 |

## Paired comparisons on chi sum (a - b)

| a | b | pairs | a wins | median difference | 95 % CI |
|---|---|---|---|---|---|
| nominal | robust | 0 | - | - | [-, -] |
| adaptive | robust | 0 | - | - | [-, -] |
| adaptive | nominal | 2 | 100 % | -4.5 | [-5, -4] |

## adaptive vs nominal: fraction of scenarios with lower chi

| output | a | b | c |
|---|---|---|---|
| th1 | 0 % | 100 % | 50 % |
| th2 | 0 % | 100 % | 100 % |

## The paper's claims, as fractions of scenarios

- robust beats nominal in intervals b, c for every output: - of 0 scenarios
- adaptive beats nominal in intervals b, c for every output: 50 % of 2 scenarios
- adaptive is best overall (lowest chi sum of all variants): - of 0 scenarios
- adaptive costs less computation than robust (median step time): - of 0 scenarios
- robust is worse than nominal before the fault (chi before the onset): - of 0 scenarios

## Other metrics (median over runs)

(k None): in k runs the metric is None (no alarm, never recovered). A list's items
are per fault (`ftc.recovery_time_s.0`: faults.0), a mapping's per its key
(`ftc.identification_error.0`: actuator 0).

| metric | robust | nominal | adaptive |
|---|---|---|---|
| ftc.chi_before_fault.th1 |  | 1 | 1 |
| ftc.chi_before_fault.th2 |  | 0 | 0 |
| ftc.detection_delay_s |  | - (2 None) | - (2 None) |
| ftc.recovery_time_s.0 |  |  | 1 |
| ftc.recovery_time_s.1 |  |  | - (2 None) |
| solver_failures |  | 1.117e+04 | 0 |
| step_time_ms.max |  | 1.000e+04 | 2 |
| step_time_ms.median |  | 1 | 2 |
| step_time_ms.p90 |  | 1 | 2 |
"""
