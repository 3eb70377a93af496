"""Fault-tolerance numbers of one run, computed on the worker (they need the trajectories)."""

from __future__ import annotations

import numpy as np


def ftc_metrics(result, config: dict) -> dict:
    """Detection, identification and pre-fault tracking of a run.

    Parameters
    ----------
    result : toolbox.result.Result
        The finished run.
    config : dict
        Its resolved experiment config.

    Returns
    -------
    dict
        ``fault_time_s`` (first fault onset, None without faults);
        ``detection_delay_s`` (first fault alarm at or after the onset, minus the
        onset; None if no alarm); ``false_alarms`` (alarms before the onset);
        ``chi_before_fault`` (output -> sum of squared errors before the onset,
        rad^2); ``identified_gain`` and ``true_gain`` (actuator index -> final
        value, for the actuators an adaptive wrapper identifies);
        ``identification_error`` (largest final abs(identified - true)).
    """
    onsets = [float(f["start_time"]) for f in config.get("faults", [])]
    onset = min(onsets) if onsets else None
    alarms = sorted(e["time"] for e in result.events if e.get("type") == "fault_alarm")
    late = [t for t in alarms if onset is not None and t >= onset - 1e-9]
    labels = result.meta["labels"]["outputs"]
    out = {
        "fault_time_s": onset,
        "detection_delay_s": late[0] - onset if late else None,
        "false_alarms": len(alarms) - len(late),
        "chi_before_fault": None,
        "identified_gain": {},
        "true_gain": {},
        "identification_error": None,
    }
    if onset is not None:
        before = result.time < onset - 1e-9
        errors = (result.references - result.outputs)[before]
        out["chi_before_fault"] = {
            n: float(np.sum(errors[:, i] ** 2)) for i, n in enumerate(labels)
        }
    identified = [w for w in config["controller"].get("wrappers", []) if w["type"] == "adaptive"]
    if identified and "gain_hat" in result.stats and len(result.stats["gain_hat"]):
        actuators = identified[-1]["actuators"]
        final = np.atleast_1d(result.stats["gain_hat"][-1])
        truth = result.actuator_gains[-1]
        out["identified_gain"] = {str(a): float(final[i]) for i, a in enumerate(actuators)}
        out["true_gain"] = {str(a): float(truth[a]) for a in actuators}
        out["identification_error"] = float(
            max(abs(final[i] - truth[a]) for i, a in enumerate(actuators))
        )
    return out
