"""Fault-tolerance metrics of a closed-loop run: detection, identification, recovery.

One implementation for ``metrics.json`` (``Result.metrics()["ftc"]``) and the
campaigns. The faults are the run's own (``Result.facts.faults``, each with a
``start_time`` in s); the fault alarms from its events
(``{"type": "fault_alarm", "time": s}``); identified gains from
``Result.identified_gains()``. The *window* of a fault is the part of the
scoring interval (:func:`toolbox.metrics.interval_bounds`, the chi intervals)
that contains its onset, from the first sample at or after the onset to the
end of that interval: the time in which the controller has to recover before
the reference moves again.
"""

from __future__ import annotations

import numpy as np

from toolbox.metrics import interval_bounds

#: a fault at 8 s starts at the sample computed as 7.999999... s (as the plant does)
_EPS = 1e-9


def fault_onsets(result) -> list[float]:
    """Start time (s) of each fault of the run, in the order given."""
    return [float(f.start_time) for f in result.facts.faults]


def ftc_metrics(result, recovery_band_deg: float = 1.0) -> dict:
    """Detection, identification and recovery numbers of a run.

    Parameters
    ----------
    result : toolbox.result.Result
        The finished run.
    recovery_band_deg : float
        Tracking error band (deg, on every output) that counts as recovered.

    Returns
    -------
    dict
        ``fault_time_s``: first onset (None without faults).
        ``detection_delay_s``: first fault alarm at or after that onset minus
        the onset (None without a fault or an alarm).
        ``false_alarms``: alarms before the first onset (all of them without a fault).
        ``chi_before_fault``: output -> sum of squared errors before the first
        onset, rad^2 (None without faults).
        ``identified_gain``, ``true_gain``, ``identification_error``: actuator
        index (str) -> median over the last (non-empty) scoring interval of the identified
        effectiveness, the true one (``Result.actuator_gains``) and of
        abs(identified - true); empty without identification.
        ``recovery_time_s``: one per fault, in config order: time from its onset
        until the largest tracking error stays inside the band for the rest of
        its window (0 if it never leaves it; None if it is outside at the
        window's end or the window is empty).
        ``max_deviation_deg``: one per fault, the largest tracking error over
        its window, deg (None if empty). ``recovery_band_deg`` as given.
    """
    onsets = fault_onsets(result)
    first = min(onsets) if onsets else None
    alarms = sorted(float(e["time"]) for e in result.events if e.get("type") == "fault_alarm")
    late = [t for t in alarms if first is not None and t >= first - _EPS]
    errors = result.references - result.outputs
    bounds = interval_bounds(result.facts.step_samples, len(errors), result.facts.chi_shift)
    out = {
        "fault_time_s": first,
        "detection_delay_s": late[0] - first if late else None,
        "false_alarms": len(alarms) - len(late),
        "chi_before_fault": _chi_before(result, errors, first),
        **identification(result, next(ab for ab in reversed(bounds) if ab[1] > ab[0])),
        "recovery_time_s": [],
        "max_deviation_deg": [],
        "recovery_band_deg": float(recovery_band_deg),
    }
    deviation = np.rad2deg(np.max(np.abs(errors), axis=1))  # (n + 1,), deg
    for onset in onsets:
        window = fault_window(result.time, bounds, onset)
        recovery, peak = recovery_after(result.time, deviation, window, onset, recovery_band_deg)
        out["recovery_time_s"].append(recovery)
        out["max_deviation_deg"].append(peak)
    return out


def fault_window(time, bounds, onset: float) -> tuple[int, int]:
    """Sample range [start, stop) from the onset to the end of its scoring interval.

    Empty (start == stop) if the onset is after the last sample.
    """
    time = np.asarray(time, float)
    start = int(np.searchsorted(time, onset - _EPS))
    stop = next((b for a, b in bounds if a <= start < b), start)
    return start, stop


def recovery_after(time, deviation, window, onset: float, band: float):
    """(recovery time s or None, peak deviation or None) of ``deviation`` over ``window``.

    Recovery is the time from ``onset`` to the first sample after which every
    deviation in the window is <= ``band``; None if the last one is outside.
    """
    a, b = window
    if b <= a:
        return None, None
    d = np.asarray(deviation, float)[a:b]
    peak = float(np.max(d))
    outside = np.flatnonzero(d > band)
    if outside.size == 0:
        return 0.0, peak
    last = outside[-1] + 1
    if last >= b - a:
        return None, peak
    return float(time[a + last] - onset), peak


def identification(result, interval: tuple[int, int]) -> dict:
    """Median identified and true effectiveness and their error over ``interval``, per actuator."""
    identified = result.identified_gains()
    a, b = interval
    b = min(b, len(result.actuator_gains))  # per-step arrays have one row less
    out = {"identified_gain": {}, "true_gain": {}, "identification_error": {}}
    for actuator, gains in sorted(identified.items()):
        g = np.asarray(gains, float)[a:b]
        truth = result.actuator_gains[a:b, actuator]
        keep = np.isfinite(g)
        if not keep.any():
            continue
        key = str(actuator)
        out["identified_gain"][key] = float(np.median(g[keep]))
        out["true_gain"][key] = float(np.median(truth[keep]))
        out["identification_error"][key] = float(np.median(np.abs(g[keep] - truth[keep])))
    return out


def _chi_before(result, errors, onset):
    if onset is None:
        return None
    before = result.time < onset - _EPS
    labels = result.facts.labels["outputs"]
    return {n: float(np.sum(errors[before, i] ** 2)) for i, n in enumerate(labels)}
