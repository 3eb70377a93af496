"""The result of one closed-loop run: arrays, metadata, metrics, files and figures."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from toolbox.ftc import ftc_metrics
from toolbox.io import atomic_write, write_json
from toolbox.metrics import chi, diagnostic_counts, interval_bounds, step_metrics, time_stats_ms

_ARRAYS = ("time", "states", "inputs", "references", "actuator_gains")


@dataclass
class Result:
    """Trajectories and per-step statistics of a run.

    Attributes
    ----------
    time : ndarray (n + 1,)
        Sample times, s.
    states : ndarray (n + 1, n_x)
        Measured states (rad, rad/s).
    inputs : ndarray (n, n_u)
        Applied torques, N m (before the actuator fault).
    references : ndarray (n + 1, n_y)
        Output references, rad.
    actuator_gains : ndarray (n, n_u)
        True actuator effectiveness during each step (the faults).
    stats : dict of str to ndarray (n, ...)
        Per-step records: ``step_time`` and ``solve_time`` (s), ``cost``,
        ``success``, ``n_evals``, ``n_solves``, ``status`` and the controller's
        diagnostics (for example ``gain_hat``).
    events : list of dict
        Controller events (for example ``{"type": "fault_alarm", "time": 8.6}``).
    meta : dict
        ``labels``, ``output_index``, ``step_samples``, ``chi_shift``,
        ``controller``, ``config`` and ``versions``.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    references: np.ndarray
    actuator_gains: np.ndarray
    stats: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    @property
    def outputs(self) -> np.ndarray:
        """Measured angles (n + 1, n_y), rad."""
        return self.states[:, list(self.meta["output_index"])]

    def metrics(self, recovery_band_deg: float | None = None, faults=None) -> dict:
        """Paper's chi per interval (rad^2), total squared error, step times (ms), failures.

        ``deadline_missed`` and ``non_finite`` sum the per-step diagnostics
        (:func:`toolbox.metrics.diagnostic_counts`). ``recovery_band_deg``:
        default the run's config ``metrics.recovery_band_deg`` (1 deg if unset).

        ``step_info`` holds per output and reference step the rise time (s),
        settling time (s) and overshoot (%) of :func:`toolbox.metrics.step_metrics`;
        ``ftc`` the fault-tolerance metrics of :func:`toolbox.ftc.ftc_metrics`
        (detection delay, false alarms, identification error, recovery time
        into ``recovery_band_deg`` and the largest deviation after each fault)
        of ``faults`` (typed fault objects; default: those of the run's config).
        """
        if faults is None:
            faults = _config_faults(self.meta)
        if recovery_band_deg is None:
            scoring = (self.meta.get("config") or {}).get("metrics") or {}
            recovery_band_deg = scoring.get("recovery_band_deg", 1.0)
        errors = self.references - self.outputs
        bounds = interval_bounds(self.meta["step_samples"], len(errors), self.meta["chi_shift"])
        table = chi(errors, bounds)
        labels = self.meta["labels"]["outputs"]
        return {
            "chi": {name: table[:, i].tolist() for i, name in enumerate(labels)},
            "chi_intervals_s": [
                [float(self.time[a]), float(self.time[b - 1])] if b > a else None for a, b in bounds
            ],
            "total_squared_error": {
                n: float(np.sum(errors[:, i] ** 2)) for i, n in enumerate(labels)
            },
            "step_time_ms": time_stats_ms(self.stats.get("step_time", [])),
            "solve_time_ms": time_stats_ms(self.stats.get("solve_time", [])),
            "evals_per_step": float(np.mean(self.stats["n_evals"]))
            if "n_evals" in self.stats
            else 0.0,
            "solver_failures": int(np.sum(~self.stats["success"]))
            if "success" in self.stats
            else 0,
            **diagnostic_counts(self.stats),
            "events": self.events,
            "step_info": step_metrics(
                self.time,
                self.outputs,
                self.references,
                self.meta["step_samples"],
                labels,
                shift=self.meta["chi_shift"],
            ),
            "ftc": ftc_metrics(self, faults, recovery_band_deg),
        }

    def identified_gains(self) -> dict[int, np.ndarray]:
        """Identified actuator gains per actuator index, each (n,); empty if none were.

        ``stats["gain_hat"]`` holds either one column per input (NaN where an
        actuator is not identified) or one per identified actuator, in the
        order of the adaptive wrapper's ``actuators`` setting (0, 1, ... if the
        config does not say).
        """
        if "gain_hat" not in self.stats:
            return {}
        gains = np.asarray(self.stats["gain_hat"], float).reshape(len(self.stats["gain_hat"]), -1)
        if gains.shape[1] == self.inputs.shape[1]:
            columns = [a for a in range(gains.shape[1]) if np.isfinite(gains[:, a]).any()]
            return {a: gains[:, a] for a in columns}
        wrappers = self.meta.get("config", {}).get("controller", {}).get("wrappers", [])
        actuators = next(
            (w["actuators"] for w in wrappers if w.get("type") == "adaptive"),
            range(gains.shape[1]),
        )
        if len(actuators) != gains.shape[1]:
            actuators = range(gains.shape[1])
        return {int(a): gains[:, i] for i, a in enumerate(actuators)}

    # -- files -------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz arrays) and its ``.json`` sibling (metadata), atomically."""
        path = Path(path).with_suffix(".npz")
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        arrays.update({f"stats/{k}": np.asarray(v) for k, v in self.stats.items()})
        for name, value in arrays.items():
            if value.dtype == object:
                raise TypeError(f"Result field {name!r} is not a plain array (dtype object)")
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
        meta = {"events": self.events, "meta": self.meta}
        write_json(path.with_suffix(".json"), meta)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Read a result written by :meth:`save` (no pickle)."""
        path = Path(path).with_suffix(".npz")
        for p in (path, path.with_suffix(".json")):
            if not p.is_file():
                raise FileNotFoundError(f"result file not found: {p}")
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(path.with_suffix(".json").read_text())
        stats = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("stats/")}
        return cls(**{n: arrays[n] for n in _ARRAYS}, stats=stats, **meta)

    # -- figures -----------------------------------------------------------
    def plot(self, path: str | Path | None = None, title: str | None = None):
        """Angles vs references (deg), torques (N m) and step times (ms); save if path given."""
        from toolbox.plotting import plot_result

        return plot_result(self, path=path, title=title)


def _config_faults(meta: dict) -> tuple:
    """The typed faults of ``meta["config"]`` (none without a config)."""
    from toolbox import registry
    from toolbox.config_loader import from_dict

    faults = (meta.get("config") or {}).get("faults") or []
    return tuple(
        from_dict(registry.get("faults", f.get("type", "loss")).settings,
                  {k: v for k, v in f.items() if k != "type"}, f"faults[{i}]")
        for i, f in enumerate(faults)
    )  # fmt: skip
