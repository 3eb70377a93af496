"""Fault-tolerance metrics of a closed-loop run: detection, identification, recovery.

One implementation for ``metrics.json`` (``Result.metrics()["ftc"]``) and the
campaigns. The faults are the run's own (``Result.facts.faults``) or the typed fault
objects passed in (each with a ``start_time`` in s; an actuator fault also has
``actuator``, a locked joint ``joint``, a sensor fault ``sensor``); the alarms are
the run's events (``{"type": "fault_alarm", "actuator": i, "time": s}``, for a lock
``{"type": "joint_lock", "joint": i, "time": s}``, for a sensor
``{"type": "sensor_alarm", "sensor": j, "time": s}``); identified gains from
``Result.identified_gains()``. An alarm names a *channel*: an actuator, a joint or
a sensor; a channel no fault acts on is healthy.

Diagnosis, per actuator fault (or lock, or sensor fault): it is *detected* by the
first alarm on its actuator (joint, sensor) at or after its onset (the *detection
delay* is that alarm's time minus the onset); a run is *isolated* when its first
alarm at or after the first onset names a faulty channel, every fault is detected,
and no alarm names a healthy channel before the run ends (so a sensor fault taken
for an actuator's is not isolated). *False alarms* are the alarms before the first
onset and those on healthy channels. The *window* of a fault is the part of the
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


#: identified within this of the true effectiveness counts as identified
GAIN_BAND = 0.05


def ftc_metrics(result, faults=None, recovery_band_deg: float = 1.0) -> dict:
    """Detection, isolation, identification and recovery numbers of a run.

    Parameters
    ----------
    result : toolbox.result.Result
        The finished run.
    faults : sequence of fault objects, optional
        The run's faults, in config order (:mod:`toolbox.models.faults`,
        :mod:`toolbox.measurement`); each has ``start_time`` (s). Default: the
        run's own, ``result.facts.faults``.
    recovery_band_deg : float
        Tracking error band (deg, on every output) that counts as recovered.

    Returns
    -------
    dict
        ``fault_time_s``: first onset (None without faults).
        ``detection_delay_s``: first fault alarm at or after that onset minus
        the onset (None without a fault or an alarm).
        ``false_alarms``: alarms before the first onset or on a healthy channel
        (all of them without a fault); ``false_alarms_before_onset`` and
        ``false_alarms_healthy`` the two kinds (an alarm may be both);
        ``false_sensor_alarms`` the sensor alarms among them.
        ``isolated``: bool, or None without a fault a diagnoser can name.
        ``missed_detections``: faults without a detection.
        ``per_fault``: one mapping per fault, in order, with ``actuator`` (None but
        for an actuator fault), ``joint`` (a lock's joint, else None), ``sensor``
        (a sensor fault's measured output, else None),
        ``onset_speed_rad_s`` (a lock's joint speed at its onset, rad/s: a joint at rest
        shows its lock only once it is asked to move; None for other faults), ``onset_s``,
        ``detected``, ``detection_delay_s`` and ``gain_settling_s``: time from the
        onset until the identified gain of its actuator stays within 0.05 of the
        true one to the end (None if it does not, or nothing is identified).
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
    if faults is None:
        faults = result.facts.faults
    onsets = [float(f.start_time) for f in faults]
    first = min(onsets) if onsets else None
    errors = result.references - result.outputs
    bounds = interval_bounds(result.facts.step_samples, len(errors), result.facts.chi_shift)
    diagnosis = diagnosis_metrics(result, faults)
    out = {
        "fault_time_s": first,
        **diagnosis,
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


def _channel(fault) -> tuple[str, int] | None:
    """What a fault acts on, as its alarms name it: ``("actuator", i)`` for an actuator
    fault, ``("joint", i)`` for a locked joint, ``("sensor", j)`` for a sensor fault."""
    for kind in ("actuator", "joint", "sensor"):
        if hasattr(fault, kind):
            return kind, int(getattr(fault, kind))
    return None


#: The alarms a diagnoser raises, and the field of each that names its channel.
_ALARMS = {"fault_alarm": "actuator", "joint_lock": "joint", "sensor_alarm": "sensor"}


def diagnosis_metrics(result, faults) -> dict:
    """The detection, isolation and false-alarm entries of :func:`ftc_metrics`.

    An actuator fault is detected by a ``fault_alarm`` on its actuator, a ``lock``
    fault by a ``joint_lock`` event on its joint, a sensor fault by a ``sensor_alarm``
    on its sensor; each alarm names one such channel.
    """
    alarms = sorted(
        (
            (float(e["time"]), (kind, None if e.get(kind) is None else int(e[kind])))
            for e in result.events
            for kind in [_ALARMS.get(e.get("type"))]
            if kind is not None
        ),
        key=lambda a: a[0],
    )
    onsets = [float(f.start_time) for f in faults]
    first = min(onsets) if onsets else None
    faulty = {_channel(f) for f in faults} - {None}
    before = [a for a in alarms if first is None or a[0] < first - _EPS]
    healthy = [a for a in alarms if a[1][1] is not None and a[1] not in faulty]
    false = {id(a): a for a in before + healthy}
    identified = result.identified_gains()
    per_fault = []
    for f in faults:
        channel = _channel(f)
        actuator = channel[1] if channel and channel[0] == "actuator" else None
        onset = float(f.start_time)
        hits = [t for t, c in alarms if channel is not None and c == channel and t >= onset - _EPS]
        settling = None
        if actuator is not None and actuator in identified:
            settling = _gain_settling(result, identified[actuator], actuator, onset)
        joint = channel[1] if channel and channel[0] == "joint" else None
        per_fault.append(
            {
                "actuator": actuator,
                "joint": joint,
                "sensor": channel[1] if channel and channel[0] == "sensor" else None,
                "onset_s": onset,
                "detected": bool(hits),
                "detection_delay_s": hits[0] - onset if hits else None,
                "gain_settling_s": settling,
                "onset_speed_rad_s": None if joint is None else _speed_at(result, joint, onset),
            }
        )
    diagnosed = [p for p, f in zip(per_fault, faults) if _channel(f) is not None]
    after = [a for a in alarms if first is not None and a[0] >= first - _EPS]
    isolated = None
    if diagnosed:
        isolated = (
            bool(after)
            and after[0][1] in faulty
            and all(p["detected"] for p in diagnosed)
            and not healthy
        )
    delays = [p["detection_delay_s"] for p in diagnosed if p["detected"]]
    return {
        "detection_delay_s": min(delays) if delays else None,
        "isolated": isolated,
        "missed_detections": sum(not p["detected"] for p in diagnosed),
        "false_alarms": len(false),
        "false_alarms_before_onset": len(before),
        "false_alarms_healthy": len(healthy),
        "false_sensor_alarms": sum(a[1][0] == "sensor" for a in false.values()),
        "per_fault": per_fault,
    }


def _speed_at(result, joint: int, onset: float) -> float | None:
    """|dq| of ``joint``, rad/s, at the first sample at or after ``onset``, in an arm's
    state [q, dq] (None past the run's end or in another state)."""
    n_q = len(result.facts.output_index)
    k = int(np.searchsorted(result.time, onset - _EPS))
    if k >= len(result.time) or result.states.shape[1] < 2 * n_q:
        return None
    return float(abs(result.states[k, n_q + joint]))


def _gain_settling(result, gains, actuator: int, onset: float) -> float | None:
    """s from ``onset`` until ``gains`` stays within GAIN_BAND of the truth; None if never."""
    time = np.asarray(result.time[: len(gains)], float)
    start = int(np.searchsorted(time, onset - _EPS))
    error = np.abs(np.asarray(gains, float)[start:] - result.actuator_gains[start:, actuator])
    if error.size == 0:
        return None
    outside = np.flatnonzero(~(error <= GAIN_BAND))
    if outside.size == 0:
        return 0.0
    if outside[-1] + 1 >= error.size:
        return None
    return float(time[start + outside[-1] + 1] - onset)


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


def tool_metrics(
    time, tool_references, tool_positions, onset: float | None, band_mm: float, orientation=None
):
    """End-effector position error of a run, mm: over the run, before and after a fault.

    Parameters
    ----------
    time : ndarray (n + 1,)
        Sample times, s.
    tool_references, tool_positions : ndarray (n + 1, 3)
        Reference and true position of the frame, m.
    onset : float or None
        The first fault's start time, s (None: a run without faults).
    band_mm : float
        Error band, mm, of the recovery time.
    orientation : ndarray (n + 1,), optional
        The frame's orientation error, deg (a reference with an orientation).

    Returns
    -------
    dict
        ``rms_mm``, ``max_mm``: the Euclidean position error over the run. ``onset_s``:
        ``onset``. ``before``, ``after``: ``{"rms_mm", "max_mm"}`` over the samples before
        the onset and from the first sample at or after it (None where there are none:
        no fault, an onset at 0 or after the run). ``recovery_s``: time from the onset to
        the first sample from which the error stays within ``band_mm`` to the end (0 if
        it never leaves the band; None if it is outside at the end, or no fault acts
        within the run). ``band_mm`` as given. With ``orientation``, ``orientation_rms_deg``
        and ``orientation_max_deg`` beside each ``rms_mm`` and ``max_mm``.
    """
    time = np.asarray(time, float)
    error = 1e3 * np.linalg.norm(
        np.asarray(tool_references, float) - np.asarray(tool_positions, float), axis=1
    )

    angle = None if orientation is None else np.asarray(orientation, float)

    def summary(part: slice):
        if error[part].size == 0:
            return None
        out = {"rms_mm": _rms(error[part]), "max_mm": float(error[part].max())}
        if angle is not None:
            out |= {
                "orientation_rms_deg": _rms(angle[part]),
                "orientation_max_deg": float(angle[part].max()),
            }
        return out

    out = {**summary(slice(None)), "onset_s": onset, "before": None, "after": None}
    out |= {"recovery_s": None, "band_mm": float(band_mm)}
    if onset is None:
        return out
    start = int(np.searchsorted(time, onset - _EPS))
    out["before"], out["after"] = summary(slice(0, start)), summary(slice(start, None))
    out["recovery_s"] = recovery_after(time, error, (start, error.size), onset, band_mm)[0]
    return out


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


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
