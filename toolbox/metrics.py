"""Tracking and timing metrics of a closed-loop run (the paper's section 7)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from toolbox.config_loader import OMIT_DEFAULT, require

#: Per-step diagnostics that count events; ``metrics.json`` holds their sums.
COUNTED_DIAGNOSTICS = ("deadline_missed", "non_finite")


@dataclass(frozen=True)
class MetricsSettings:
    """How a run is scored (the config's ``metrics`` block).

    Attributes
    ----------
    recovery_band_deg : float
        Tracking-error band, deg, of the FTC recovery time
        (:func:`toolbox.ftc.ftc_metrics`): after a fault, the time until the
        error stays inside it.
    tracking_band_deg : float
        Band around the reference, deg: the tracking metrics count the time
        each output spends outside it (:func:`tracking_metrics`).
    tool_band_mm : float
        End-effector position error band, mm, of the recovery time after a fault
        (:func:`toolbox.ftc.tool_metrics`).
    """

    recovery_band_deg: float = 1.0
    tracking_band_deg: float = field(default=2.0, metadata={OMIT_DEFAULT: True})
    tool_band_mm: float = field(default=5.0, metadata={OMIT_DEFAULT: True})

    def __post_init__(self):
        for key in ("recovery_band_deg", "tracking_band_deg"):
            value = getattr(self, key)
            require(value > 0, key, f"must be > 0 deg, got {value}")
        require(self.tool_band_mm > 0, "tool_band_mm", f"must be > 0 mm, got {self.tool_band_mm}")


def diagnostic_counts(stats: dict) -> dict[str, int]:
    """Sums over the run of the counting diagnostics (:data:`COUNTED_DIAGNOSTICS`).

    ``deadline_missed``: steps whose applied plan was stopped at the time
    budget; ``non_finite``: non-finite events (predictions, costs, replays).
    0 when the controller does not record one (no budget, no NMPC).
    """
    return {
        key: int(np.sum(np.asarray(stats[key], float))) if key in stats else 0
        for key in COUNTED_DIAGNOSTICS
    }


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


def tracking_metrics(
    errors: np.ndarray, bounds: list[tuple[int, int]], dt: float, band_deg: float, labels
) -> dict[str, dict[str, list[float]]]:
    """RMS and largest tracking error and time outside a band, per segment and output.

    Parameters
    ----------
    errors : ndarray (n, n_y)
        Reference minus output, rad.
    bounds : list of (int, int)
        Sample ranges of the segments (:func:`interval_bounds`).
    dt : float
        Sampling period, s (a sample outside the band counts ``dt``).
    band_deg : float
        Half-width of the band around the reference, deg.
    labels : sequence of str
        Output names.

    Returns
    -------
    dict
        Per output ``{"rms_deg": [...], "max_deg": [...], "outside_band_s": [...]}``,
        one value per segment (nan for an empty one).
    """
    degrees = np.rad2deg(np.abs(np.asarray(errors, float)))
    table = {}
    for i, name in enumerate(labels):
        rows = {"rms_deg": [], "max_deg": [], "outside_band_s": []}
        for a, b in bounds:
            segment = degrees[a:b, i]
            empty = segment.size == 0
            rows["rms_deg"].append(float("nan") if empty else float(np.sqrt(np.mean(segment**2))))
            rows["max_deg"].append(float("nan") if empty else float(segment.max()))
            rows["outside_band_s"].append(
                float("nan") if empty else float(np.sum(segment > band_deg) * dt)
            )
        table[name] = rows
    return table


def joint_limit_margins(outputs: np.ndarray, limits: dict | None, labels) -> dict | None:
    """The smallest distance of each joint to its position limits over a run.

    Parameters
    ----------
    outputs : ndarray (n, n_y)
        Joint angles, rad.
    limits : dict or None
        ``lower_deg`` and ``upper_deg``, one value per joint (None: no limit on that
        side), as :attr:`toolbox.result.RunFacts.position_limits`.
    labels : sequence of str
        Joint names.

    Returns
    -------
    dict or None
        ``margin_deg``: joint name -> the minimum over the run of the distance to the
        nearer limit, deg, negative where a limit was passed (None for a joint without
        limits); ``worst_joint`` and ``worst_margin_deg``: the joint with the smallest
        margin and that margin. None without limits.
    """
    if not limits:
        return None
    degrees = np.rad2deg(np.asarray(outputs, float))
    margins = {}
    for i, name in enumerate(labels):
        lower, upper = limits["lower_deg"][i], limits["upper_deg"][i]
        sides = [degrees[:, i] - lower] if lower is not None else []
        sides += [upper - degrees[:, i]] if upper is not None else []
        margins[name] = float(np.min(sides)) if sides else None
    limited = {name: m for name, m in margins.items() if m is not None}
    if not limited:
        return None
    worst = min(limited, key=limited.get)
    return {"margin_deg": margins, "worst_joint": worst, "worst_margin_deg": limited[worst]}


def time_stats_ms(seconds: np.ndarray) -> dict[str, float]:
    """Median, 90th and 99th percentiles and maximum of durations in s, reported in ms."""
    ms = np.asarray(seconds, float) * 1e3
    if ms.size == 0:
        return {key: float("nan") for key in ("median", "p90", "p99", "max")}
    return {
        "median": float(np.median(ms)),
        "p90": float(np.percentile(ms, 90)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
    }


def step_metrics(
    time, outputs, references, step_samples, labels=None, shift: int = 0, min_samples: int = 3
):
    """Rise time, settling time and overshoot of each reference step, via ``control.step_info``.

    Interval i is the scoring interval of step i (``shift`` samples before the
    step to ``shift`` samples before the next one, the last to the end), taken
    relative to the previous reference value
    (``references[s - 1]``; for a step at sample 0, the initial output) and
    scored against the step size ``references[s] - previous`` as ``yfinal``,
    with the segment's times counted from 0. Rise time is 10 % to 90 %,
    settling is to within 2 % of the step size.

    Parameters
    ----------
    time : ndarray (n,)
        Sample times, s.
    outputs, references : ndarray (n, n_y)
        Measured outputs and their references.
    step_samples : sequence of int
        First sample of each reference step.
    labels : sequence of str, optional
        Output names (default ``y0``, ``y1``, ...).
    shift : int
        Segments are the scoring intervals of :func:`interval_bounds`: they
        start ``shift`` samples before each step (the NMPC's anticipation) and
        times are counted from the segment's start.
    min_samples : int
        Shorter segments give NaNs.

    Returns
    -------
    dict of str to list of dict
        Per output, one ``{"rise_time": s, "settling_time": s, "overshoot_pct": %}``
        per interval. NaN where undefined: zero step size, too short a segment,
        a response that never reaches 90 % of the step (its overshoot is 0) or
        never settles.
    """
    import control

    time = np.asarray(time, float)
    outputs = np.atleast_2d(np.asarray(outputs, float).T).T
    references = np.atleast_2d(np.asarray(references, float).T).T
    n, n_y = outputs.shape
    labels = [f"y{i}" for i in range(n_y)] if labels is None else list(labels)
    nan = float("nan")
    table: dict[str, list[dict[str, float]]] = {name: [] for name in labels}
    for step, (a, b) in zip(step_samples, interval_bounds(step_samples, n, shift)):
        step = int(step)
        for i, name in enumerate(labels):
            row = {"rise_time": nan, "settling_time": nan, "overshoot_pct": nan}
            table[name].append(row)
            if b - a < min_samples or step >= n:
                continue
            previous = references[step - 1, i] if step > 0 else outputs[0, i]
            size = references[step, i] - previous
            if not np.isfinite(size) or abs(size) < 1e-12:
                continue
            response = outputs[a:b, i] - previous
            if not np.any(np.sign(size) * (response - 0.9 * size) >= 0):
                row["overshoot_pct"] = 0.0  # never reaches 90 %: no rise, no settling
                continue
            info = control.step_info(response, T=time[a:b] - time[a], yfinal=size)
            row.update(
                rise_time=float(info["RiseTime"]),
                settling_time=float(info["SettlingTime"]),
                overshoot_pct=float(info["Overshoot"]),
            )
    return table
