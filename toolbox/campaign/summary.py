"""Campaign statistics: chi per variant, paired comparisons, the paper's claims as fractions.

Input is one *record* per run: ``{"run_id", "variant", "scenario", "state",
"metrics"}`` (metrics None unless done). chi values are the paper's per-interval
sums of squared angle errors (rad^2); "chi sum" adds them over intervals and
outputs (NaN intervals, past the end of a short run, count as 0).

Scalar metrics are summarized under their dotted key; a list of numbers (the
per-fault ``ftc.recovery_time_s`` and ``ftc.max_deviation_deg``, one item per
fault in config order) per index, ``ftc.recovery_time_s.0`` for the first
fault, as the sweep's keys name faults. A None value (never recovered, no
alarm) is counted in ``n_none``, apart from the ``n`` finite values.
"""

from __future__ import annotations

import math
import string
import warnings
from itertools import combinations

import numpy as np

from toolbox.campaign.spec import canonical_json

#: metric keys not summarized as scalars (tables of their own, or not numbers)
_SKIP = {"chi", "chi_intervals_s", "events", "step_info", "ftc.identified_gain", "ftc.true_gain"}


def chi_sum(metrics: dict) -> float:
    """chi summed over intervals and outputs, rad^2."""
    return float(np.nansum([np.nansum(v) for v in metrics["chi"].values()]))


def stats(values) -> dict:
    """n, mean, median and 95th percentile of the finite values (None when there are none).

    ``n_none`` counts the None values (a run without recovery, without an
    alarm): they are not numbers, but they are not dropped either.
    """
    values = list(values)
    n_none = sum(x is None for x in values)
    v = np.asarray([x for x in values if x is not None], float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "n_none": n_none, "mean": None, "median": None, "p95": None}
    return {
        "n": int(v.size),
        "n_none": n_none,
        "mean": float(np.mean(v)),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
    }


def flatten(metrics: dict, prefix: str = "") -> dict[str, float | None]:
    """Numeric leaves of a metrics dict as dotted key -> value (None kept).

    A list of numbers and Nones gives one key per index (``ftc.recovery_time_s.0``);
    lists holding anything else are skipped.
    """
    flat = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if name in _SKIP:
            continue
        if isinstance(value, dict):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, list):
            if all(x is None or _is_number(x) for x in value):
                flat.update({f"{name}.{i}": x for i, x in enumerate(value)})
        elif value is None or _is_number(value):
            flat[name] = value
    return flat


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def bootstrap_median_ci(diff, n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> list:
    """Percentile bootstrap interval of the median of ``diff`` (seeded)."""
    d = np.asarray(diff, float)
    if d.size == 0:
        return [None, None]
    rng = np.random.default_rng(seed)
    medians = np.median(d[rng.integers(0, d.size, (n_boot, d.size))], axis=1)
    tail = 100 * (1 - level) / 2
    return [float(np.percentile(medians, tail)), float(np.percentile(medians, 100 - tail))]


def bootstrap_rate_ci(flags, n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> dict:
    """Rate of True among ``flags`` (None dropped) with its percentile bootstrap interval."""
    f = np.asarray([bool(x) for x in flags if x is not None], float)
    if f.size == 0:
        return {"n": 0, "rate": None, "ci95": [None, None]}
    rng = np.random.default_rng(seed)
    rates = np.mean(f[rng.integers(0, f.size, (n_boot, f.size))], axis=1)
    tail = 100 * (1 - level) / 2
    ci = [float(np.percentile(rates, tail)), float(np.percentile(rates, 100 - tail))]
    return {"n": int(f.size), "rate": float(np.mean(f)), "ci95": ci}


def diagnosis_rates(done: list[dict], n_boot: int = 2000, seed: int = 0) -> dict:
    """Per variant: isolation, detection, false-alarm and identification rates (bootstrap CI).

    ``detected`` and ``detection_delay_s`` count the actuator faults and the locks;
    ``identified_1s``: per actuator fault, the gain stays within 0.05 of the truth
    from at most 1 s after the onset on; ``sensor_detected`` and
    ``sensor_detection_delay_s`` count the sensor faults (a sensor alarm on their
    sensor); ``false_sensor_alarm_runs``: runs with a sensor alarm on a healthy sensor
    or before the onset.
    """
    ftc = [m["ftc"] for m in done if "isolated" in m.get("ftc", {})]
    faults = [
        p
        for f in ftc
        for p in f["per_fault"]
        if p["actuator"] is not None or p.get("joint") is not None
    ]
    gains = [p for p in faults if p["actuator"] is not None]
    sensors = [p for f in ftc for p in f["per_fault"] if p.get("sensor") is not None]
    settled = [p["gain_settling_s"] is not None and p["gain_settling_s"] <= 1.0 for p in gains]
    return {
        "isolated": bootstrap_rate_ci([f["isolated"] for f in ftc], n_boot, seed),
        "detected": bootstrap_rate_ci([p["detected"] for p in faults], n_boot, seed),
        "false_alarm_runs": bootstrap_rate_ci([f["false_alarms"] > 0 for f in ftc], n_boot, seed),
        "alarm_before_onset_runs": bootstrap_rate_ci(
            [f["false_alarms_before_onset"] > 0 for f in ftc], n_boot, seed
        ),
        "identified_1s": bootstrap_rate_ci(settled, n_boot, seed),
        "detection_delay_s": stats(p["detection_delay_s"] for p in faults),
        "sensor_detected": bootstrap_rate_ci([p["detected"] for p in sensors], n_boot, seed),
        "sensor_detection_delay_s": stats(p["detection_delay_s"] for p in sensors),
        "false_sensor_alarm_runs": bootstrap_rate_ci(
            [f["false_sensor_alarms"] > 0 for f in ftc if "false_sensor_alarms" in f], n_boot, seed
        ),
    }


def scenario_key(record: dict) -> str:
    """What pairs a run with the other variants' runs of the same scenario."""
    return canonical_json(record["scenario"])


def paired(records: list[dict], a: str, b: str) -> list[tuple[dict, dict]]:
    """Done runs of variants ``a`` and ``b`` on the same scenario, as (metrics a, metrics b)."""
    by = {}
    for r in records:
        if r["metrics"] is not None and r["variant"] in (a, b):
            by.setdefault(scenario_key(r), {})[r["variant"]] = r["metrics"]
    return [(m[a], m[b]) for _, m in sorted(by.items()) if a in m and b in m]


def tool_error_after(metrics: dict) -> float:
    """The tool's RMS position error after the first fault's onset (the whole run without
    a fault), mm; NaN for a run without an end-effector reference."""
    tool = metrics.get("tool")
    if tool is None:
        return float("nan")
    part = tool["after"] if tool.get("after") is not None else tool
    return float(part["rms_mm"])


def compare(records, a: str, b: str, n_boot: int = 2000, seed: int = 0, score=chi_sum) -> dict:
    """How ``a`` does against ``b`` on ``score(metrics)`` (default chi sum; lower is better):
    win fraction, median difference (a - b), CI."""
    pairs = paired(records, a, b)
    diff = np.array([score(ma) - score(mb) for ma, mb in pairs])
    return {
        "a": a,
        "b": b,
        "n": len(pairs),
        "win_fraction": float(np.mean(diff < 0)) if len(pairs) else None,
        "median_difference": float(np.median(diff)) if len(pairs) else None,
        "ci95": bootstrap_median_ci(diff, n_boot, seed),
    }


def beats_later(ma: dict, mb: dict) -> bool:
    """Whether run a has lower chi than run b in every interval after the first, every output."""
    return all(
        np.all(np.asarray(ma["chi"][k][1:], float) < np.asarray(mb["chi"][k][1:], float))
        for k in mb["chi"]
    )


def win_table(records, a: str, b: str) -> dict[str, list]:
    """Output -> per interval, the fraction of paired scenarios where ``a`` has lower chi
    (among the pairs where both are finite; None where there is none: an interval
    after the end of the runs)."""
    pairs = paired(records, a, b)
    if not pairs:
        return {}
    outputs = list(pairs[0][1]["chi"])
    n_int = len(pairs[0][1]["chi"][outputs[0]])

    def fraction(k, i):
        both = [(ma["chi"][k][i], mb["chi"][k][i]) for ma, mb in pairs]
        both = [(x, y) for x, y in both if _finite(x) and _finite(y)]
        return float(np.mean([x < y for x, y in both])) if both else None

    return {k: [fraction(k, i) for i in range(n_int)] for k in outputs}


def _over_runs(reduce, values) -> np.ndarray:
    """``reduce`` (nanmean, nanmedian) over runs per interval; NaN, without a warning, for
    an interval that no run reached."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return reduce(np.asarray(values, float), axis=0)


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def claims(records, variants) -> list[dict]:
    """The paper's claims, each as the fraction of (paired) scenarios where it holds."""
    ref = "nominal" if "nominal" in variants else variants[0]
    out = []

    def fraction(text, pairs, test):
        n = len(pairs)
        holds = sum(bool(test(*p)) for p in pairs)
        out.append({"claim": text, "n": n, "fraction": holds / n if n else None})

    for v in variants:
        if v != ref:
            later = ", ".join(_interval_names(records)[1:])
            fraction(
                f"{v} beats {ref} in intervals {later} for every output",
                paired(records, v, ref),
                beats_later,
            )
    if {"adaptive", "robust"} <= set(variants):
        groups = _by_scenario(records, variants)
        fraction(
            "adaptive is best overall (lowest chi sum of all variants)",
            [(g,) for g in groups],
            lambda g: min(g, key=lambda v: chi_sum(g[v])) == "adaptive",
        )
        fraction(
            "adaptive costs less computation than robust (median step time)",
            paired(records, "adaptive", "robust"),
            lambda ma, mb: ma["step_time_ms"]["median"] < mb["step_time_ms"]["median"],
        )
    if {"robust", "nominal"} <= set(variants):
        fraction(
            "robust is worse than nominal before the fault (chi before the onset)",
            [p for p in paired(records, "robust", "nominal") if p[0]["ftc"]["chi_before_fault"]],
            lambda ma, mb: _before(ma) > _before(mb),
        )
    return out


def summarize(records: list[dict], variants, n_boot: int = 2000, seed: int = 0) -> dict:
    """The campaign's ``summary.json`` content."""
    variants = list(variants)
    states = [r["state"] for r in records]
    summary = {
        "runs": {
            "total": len(records),
            "done": states.count("done"),
            "failed": states.count("failed"),
        },
        "intervals": _interval_names(records),
        "variants": {},
    }
    for v in variants:
        done = [r["metrics"] for r in records if r["variant"] == v and r["metrics"] is not None]
        entry = {"runs": len(done), "chi_sum": stats(chi_sum(m) for m in done)}
        if done:
            entry["chi_interval"] = {
                k: {
                    "mean": _nan_to_none(_over_runs(np.nanmean, [m["chi"][k] for m in done])),
                    "median": _nan_to_none(_over_runs(np.nanmedian, [m["chi"][k] for m in done])),
                }
                for k in done[0]["chi"]
            }
            flat = [flatten(m) for m in done]
            keys = sorted({k for f in flat for k in f})
            entry["metrics"] = {k: stats(f[k] for f in flat if k in f) for k in keys}
            entry["diagnosis"] = diagnosis_rates(done, n_boot, seed)
        summary["variants"][v] = entry
    summary["comparisons"] = [
        compare(records, a, b, n_boot, seed) for b, a in combinations(variants, 2)
    ]
    if any(r["metrics"] is not None and r["metrics"].get("tool") for r in records):
        summary["tool_comparisons"] = [
            compare(records, a, b, n_boot, seed, score=tool_error_after)
            for b, a in combinations(variants, 2)
        ]
    ref = "nominal" if "nominal" in variants else variants[0]
    summary["win_fractions"] = {
        f"{v} vs {ref}": win_table(records, v, ref) for v in variants if v != ref
    }
    summary["claims"] = claims(records, variants)
    return summary


def to_markdown(summary: dict) -> str:
    """``summary.md``: the runs, chi per variant and interval, comparisons and claims."""
    r = summary["runs"]
    lines = [
        "# Campaign summary",
        "",
        f"Runs: {r['total']} total, {r['done']} done, {r['failed']} failed.",
        "",
    ]
    if "tool_comparisons" in summary:  # an end-effector path: its error is the measure
        title = "the tool's RMS position error after the first fault (mm, a - b)"
        lines += _comparison_lines(title, summary["tool_comparisons"])[1:]
        lines += [
            "",
            "The runs follow an end-effector path: their joint-space reference is the rest",
            "posture, so chi below measures the joints' distance from it, not tracking.",
            "",
        ]
    lines += [
        "## chi summed over intervals and outputs (rad^2)",
        "",
        "| variant | runs | mean | median | p95 |",
        "|---|---|---|---|---|",
    ]
    for name, v in summary["variants"].items():
        s = v["chi_sum"]
        lines.append(
            f"| {name} | {v['runs']} | {_f(s['mean'])} | {_f(s['median'])} | {_f(s['p95'])} |"
        )
    names = summary["intervals"]
    for stat in ("mean", "median"):
        lines += ["", f"## chi per interval, {stat} over scenarios (rad^2)", ""]
        header = None
        for name, v in summary["variants"].items():
            table = v.get("chi_interval", {})
            if header is None and table:
                cols = [f"{k} ({names[i]})" for i in range(len(names)) for k in table]
                header = ["| variant | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
                lines += header
            if table:
                cells = [_f(table[k][stat][i]) for i in range(len(names)) for k in table]
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += _comparison_lines("chi sum (a - b)", summary["comparisons"])
    for pair, table in summary["win_fractions"].items():
        if table:
            lines += ["", f"## {pair}: fraction of scenarios with lower chi", ""]
            lines += ["| output | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
            for k, row in table.items():
                lines.append(f"| {k} | " + " | ".join(_pct(x) for x in row) + " |")
    lines += ["", "## The paper's claims, as fractions of scenarios", ""]
    for c in summary["claims"]:
        lines.append(f"- {c['claim']}: {_pct(c['fraction'])} of {c['n']} scenarios")
    lines += [
        "",
        "## Other metrics (median over runs)",
        "",
        "(k None): in k runs the metric is None (no alarm, never recovered). A list's items",
        "are per fault (`ftc.recovery_time_s.0`: faults.0), a mapping's per its key",
        "(`ftc.identification_error.0`: actuator 0).",
        "",
    ]
    keys = sorted({k for v in summary["variants"].values() for k in v.get("metrics", {})})
    variants = list(summary["variants"])
    lines += ["| metric | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for k in keys:
        cells = [_metric_cell(summary["variants"][v].get("metrics", {}).get(k)) for v in variants]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _comparison_lines(title: str, comparisons: list[dict]) -> list[str]:
    lines = ["", f"## Paired comparisons on {title}", ""]
    lines += [
        "| a | b | pairs | a wins | median difference | 95 % CI |",
        "|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        ci = c["ci95"]
        lines.append(
            f"| {c['a']} | {c['b']} | {c['n']} | {_pct(c['win_fraction'])} | "
            f"{_f(c['median_difference'])} | [{_f(ci[0])}, {_f(ci[1])}] |"
        )
    return lines


def _metric_cell(s: dict | None) -> str:
    if s is None:
        return ""
    cell = _f(s["median"])
    return f"{cell} ({s['n_none']} None)" if s.get("n_none") else cell


def _interval_names(records) -> list[str]:
    for r in records:
        if r["metrics"] is not None:
            n = len(next(iter(r["metrics"]["chi"].values())))
            return [string.ascii_lowercase[i] if i < 26 else str(i) for i in range(n)]
    return []


def _by_scenario(records, variants) -> list[dict]:
    groups = {}
    for r in records:
        if r["metrics"] is not None:
            groups.setdefault(scenario_key(r), {})[r["variant"]] = r["metrics"]
    return [g for _, g in sorted(groups.items()) if set(variants) <= set(g)]


def _before(metrics) -> float:
    return float(sum(metrics["ftc"]["chi_before_fault"].values()))


def _nan_to_none(values) -> list:
    return [None if not math.isfinite(x) else float(x) for x in np.atleast_1d(values)]


def _f(x) -> str:
    if x is None:
        return "-"
    return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.3e}"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"
