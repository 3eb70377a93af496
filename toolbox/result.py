"""The result of one closed-loop run: arrays, the run's facts, metrics, files and figures."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from toolbox import registry
from toolbox.config_loader import convert
from toolbox.ftc import ftc_metrics, tool_metrics
from toolbox.io import atomic_write, write_json
from toolbox.metrics import (
    chi,
    diagnostic_counts,
    interval_bounds,
    joint_limit_margins,
    step_metrics,
    time_stats_ms,
    tracking_metrics,
)

_ARRAYS = ("time", "states", "inputs", "references", "actuator_gains")
#: arrays only some runs have (None in the others; absent from older files)
_OPTIONAL_ARRAYS = ("tool_references", "tool_positions", "tool_orientation_errors")
_FAULT = registry.tagged("faults", default="loss")
_REFERENCE = registry.tagged("references", default="steps")


@dataclass
class RunFacts:
    """What a run must remember besides its arrays; metrics and figures read these.

    Attributes
    ----------
    name : str
        Label of the run.
    dt : float
        Sampling period, s.
    labels : dict of str to list of str
        ``states``, ``inputs`` and ``outputs`` labels of the plant.
    output_index : tuple of int
        Indices of the controlled outputs in the state.
    step_samples : tuple of int
        Sample of each reference step (the chi intervals start there).
    chi_shift : int
        Samples by which the chi intervals start early (the horizon: the
        controller moves this early before a step it previews).
    controller : str
        The controller stack as it prints (``Adaptive<NMPC(...)>``).
    faults : tuple of fault settings
        The faults of the run, plant and sensor ones, in the order given.
    reference : reference settings or None
        The reference the run followed.
    scenario : dict or None
        The campaign scenario of the run (dotted key -> value), if any.
    build : dict
        How the controller was built: ``build_s`` (s), the compiled functions'
        record (compile time, any fall back to CasADi's virtual machine), and
        ``default_estimator: ekf`` when the estimator is the EKF with its defaults
        that ``nmpc.offset: disturbance_observer`` gets without ``controller.estimator``.
    versions : dict of str to str
        Python and package versions.
    recovery_band_deg : float
        Tracking-error band, deg, of the FTC recovery time.
    tracking_band_deg : float
        Band, deg, of the time-outside-the-band tracking metric.
    output_limits : dict or None
        The soft limits the controller kept: ``lower_deg``, ``upper_deg``,
        ``speed_deg_s`` (None where none), or None.
    position_limits : dict or None
        The plant's joint position limits of the outputs: ``lower_deg``, ``upper_deg``
        (None where none), or None for a plant without limits.
    tool_band_mm : float
        Band, mm, of the end-effector recovery time.
    config : dict or None
        The resolved config of a run built from one.
    """

    name: str
    dt: float
    labels: dict
    output_index: tuple[int, ...]
    step_samples: tuple[int, ...]
    chi_shift: int
    controller: str = ""
    faults: tuple = ()
    reference: Any = None
    scenario: dict | None = None
    build: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    recovery_band_deg: float = 1.0
    tracking_band_deg: float = 2.0
    output_limits: dict | None = None
    position_limits: dict | None = None
    tool_band_mm: float = 5.0
    config: dict | None = None

    def to_json(self) -> dict:
        """Plain data (faults and reference as their config mappings)."""
        data = asdict(self) | {"faults": [_FAULT.dump(f) for f in self.faults]}
        data["reference"] = None if self.reference is None else _REFERENCE.dump(self.reference)
        return data

    @classmethod
    def from_json(cls, data: dict) -> RunFacts:
        """The facts :meth:`to_json` wrote (faults and reference through the registry)."""
        known = {f.name for f in fields(cls)}
        data = {k: v for k, v in data.items() if k in known}
        data["faults"] = convert(
            tuple[Annotated[Any, _FAULT], ...], data.get("faults", []), "faults"
        )
        if data.get("reference") is not None:
            data["reference"] = convert(Annotated[Any, _REFERENCE], data["reference"], "reference")
        for key in ("output_index", "step_samples"):
            data[key] = tuple(int(i) for i in data[key])
        return cls(**data)


@dataclass
class Result:
    """Trajectories and per-step statistics of a run.

    Attributes
    ----------
    time : ndarray (n + 1,)
        Sample times, s.
    states : ndarray (n + 1, n_x)
        True states of the plant (rad, rad/s), not the sensor readings
        (``stats["measurement"]`` when there are sensors).
    inputs : ndarray (n, n_u)
        Applied torques, N m (before the actuator fault).
    references : ndarray (n + 1, n_y)
        Output references, rad.
    actuator_gains : ndarray (n, n_u)
        True actuator effectiveness during each step (the faults).
    stats : dict of str to ndarray (n, ...)
        Per-step records: ``step_time`` (s, the whole decision: estimator,
        wrappers and solve), ``solve_time`` (s), ``cost``,
        ``success``, ``n_evals``, ``n_solves``, ``status`` and the controller's
        diagnostics (for example ``gain_hat``).
    events : list of dict
        Controller events (for example ``{"type": "fault_alarm", "time": 8.6}``).
    facts : RunFacts
        What the run was: labels, faults, reference, scenario, build info.
    tool_references, tool_positions : ndarray (n + 1, 3) or None
        The end-effector reference and the true position of its frame, m, in the world
        frame of the plant's dynamics, for a run with an end-effector reference
        (:func:`toolbox.references.tool_signals`); None otherwise.
    tool_orientation_errors : ndarray (n + 1,) or None
        For an end-effector reference that gives an orientation: the angle between the
        frame's orientation and the reference's, deg; None otherwise.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    references: np.ndarray
    actuator_gains: np.ndarray
    stats: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    facts: RunFacts | None = None
    tool_references: np.ndarray | None = None
    tool_positions: np.ndarray | None = None
    tool_orientation_errors: np.ndarray | None = None

    @property
    def outputs(self) -> np.ndarray:
        """True controlled angles (n + 1, n_y), rad."""
        return self.states[:, list(self.facts.output_index)]

    def metrics(self, recovery_band_deg: float | None = None, faults=None) -> dict:
        """chi per segment (rad^2; the paper's per step interval), tracking errors, step times.

        ``deadline_missed`` and ``non_finite`` sum the per-step diagnostics
        (:func:`toolbox.metrics.diagnostic_counts`). ``recovery_band_deg``:
        default the run's ``facts.recovery_band_deg``.

        ``tracking`` holds per output and segment (the chi intervals: between steps or
        waypoints, per period of a sine) the RMS and largest error (deg) and the time
        outside ``metrics.tracking_band_deg`` (s; :func:`toolbox.metrics.tracking_metrics`).
        ``step_info`` holds per output and reference step the rise time (s),
        settling time (s) and overshoot (%) of :func:`toolbox.metrics.step_metrics`;
        ``ftc`` the fault-tolerance metrics of :func:`toolbox.ftc.ftc_metrics`
        (detection delay, false alarms, identification error, recovery time
        into ``recovery_band_deg`` and the largest deviation after each fault)
        of ``faults`` (typed fault objects; default: those of the run's config).

        ``tool`` holds the end-effector position errors (mm) of a run with tool signals,
        over the run and before and after the first fault's onset, and the recovery
        time into ``metrics.tool_band_mm`` (:func:`toolbox.ftc.tool_metrics`); None
        without. ``joint_limits`` holds per joint the smallest margin to the plant's
        position limits over the run, deg (:func:`toolbox.metrics.joint_limit_margins`);
        None for a plant without limits.
        """
        facts = self.facts
        if faults is None:
            faults = facts.faults
        if recovery_band_deg is None:
            recovery_band_deg = facts.recovery_band_deg
        band_deg = facts.tracking_band_deg
        errors = self.references - self.outputs
        bounds = interval_bounds(facts.step_samples, len(errors), facts.chi_shift)
        table = chi(errors, bounds)
        labels = facts.labels["outputs"]
        return {
            "chi": {name: table[:, i].tolist() for i, name in enumerate(labels)},
            "chi_intervals_s": [
                [float(self.time[a]), float(self.time[b - 1])] if b > a else None for a, b in bounds
            ],
            "tracking": tracking_metrics(errors, bounds, self._dt(), band_deg, labels),
            "tracking_band_deg": band_deg,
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
                facts.step_samples,
                labels,
                shift=facts.chi_shift,
            ),
            "ftc": ftc_metrics(self, faults, recovery_band_deg),
            "tool": self._tool_metrics(faults),
            "joint_limits": joint_limit_margins(self.outputs, facts.position_limits, labels),
        }

    def _tool_metrics(self, faults) -> dict | None:
        if self.tool_references is None or self.tool_positions is None:
            return None
        onsets = [float(f.start_time) for f in faults]
        onset = min(onsets) if onsets else None
        return tool_metrics(
            self.time,
            self.tool_references,
            self.tool_positions,
            onset,
            self.facts.tool_band_mm,
            self.tool_orientation_errors,
        )

    def _dt(self) -> float:
        """Sampling period, s."""
        return float(self.facts.dt)

    def identified_gains(self) -> dict[int, np.ndarray]:
        """Identified actuator gains per actuator index, each (n,); empty if none were.

        ``stats["gain_hat"]`` holds one column per input, NaN where an actuator
        is not identified.
        """
        if "gain_hat" not in self.stats:
            return {}
        gains = np.asarray(self.stats["gain_hat"], float).reshape(len(self.stats["gain_hat"]), -1)
        if gains.shape[1] != self.inputs.shape[1]:
            raise ValueError(
                f"stats['gain_hat'] needs one column per input ({self.inputs.shape[1]}), "
                f"got {gains.shape[1]}"
            )
        return {a: gains[:, a] for a in range(gains.shape[1]) if np.isfinite(gains[:, a]).any()}

    # -- files -------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz arrays) and its ``.json`` sibling (metadata), atomically."""
        path = Path(path).with_suffix(".npz")
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        arrays.update(
            {
                name: getattr(self, name)
                for name in _OPTIONAL_ARRAYS
                if getattr(self, name) is not None
            }
        )
        arrays.update({f"stats/{k}": np.asarray(v) for k, v in self.stats.items()})
        for name, value in arrays.items():
            if value.dtype == object:
                raise TypeError(f"Result field {name!r} is not a plain array (dtype object)")
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
        write_json(
            path.with_suffix(".json"), {"events": self.events, "facts": self.facts.to_json()}
        )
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
        info = json.loads(path.with_suffix(".json").read_text())
        if not isinstance(info, dict) or "facts" not in info:
            raise ValueError(f"{path.with_suffix('.json')}: not a result file of this version")
        stats = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("stats/")}
        return cls(
            **{n: arrays[n] for n in _ARRAYS},
            **{n: arrays.get(n) for n in _OPTIONAL_ARRAYS},
            stats=stats,
            events=info["events"],
            facts=RunFacts.from_json(info["facts"]),
        )

    # -- figures -----------------------------------------------------------
    def plot(self, path: str | Path | None = None, title: str | None = None):
        """Angles vs references (deg), torques (N m) and step times (ms); save if path given."""
        from toolbox.plotting import plot_result

        return plot_result(self, path=path, title=title)

    def draw(self, folder: str | Path, title: str | None = None) -> list[Path]:
        """A run folder's figures: ``trajectories.png`` (:meth:`plot`) and, for a run with an
        end-effector reference, ``tool.png`` (:func:`toolbox.plotting.plot_tool`); returns
        their paths."""
        import matplotlib.pyplot as plt

        from toolbox.plotting import plot_tool

        folder = Path(folder)
        paths = [folder / "trajectories.png"]
        plt.close(self.plot(paths[0], title=title))
        if self.tool_positions is not None:
            paths.append(folder / "tool.png")
            plt.close(plot_tool(self, paths[1], title=title))
        return paths
