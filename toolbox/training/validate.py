"""Validation of a predictor against the plant: free-run errors, figures, ``validation.json``.

Needs numpy, CasADi and matplotlib only (no torch).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from toolbox.io import write_json
from toolbox.predictors.base import Predictor
from toolbox.training.config import ValidationConfig
from toolbox.training.data import Trajectories

logger = logging.getLogger(__name__)


def angle_labels(predictor: Predictor) -> tuple[str, ...]:
    """Labels of the angles, the first half of the states ``[q, dq]``."""
    return tuple(predictor.state_labels[: predictor.n_x // 2])


def _batch_step(predictor: Predictor):
    """``f(x (n, n_x), u (n, n_u)) -> (n, n_x)`` with healthy gains."""
    if hasattr(predictor, "step_many"):
        return predictor.step_many
    cache = {}

    def step(x, u):
        n = len(x)
        if n not in cache:
            cache[n] = predictor.function.map(n)
        p = np.ones((predictor.n_p, n))
        return np.asarray(cache[n](x.T, u.T, p)).T

    return step


def free_run(predictor: Predictor, traj: Trajectories, horizon: int, stride: int) -> np.ndarray:
    """Angle errors (rad) of free runs started on the true state every ``stride`` samples.

    Returns
    -------
    ndarray, shape (n_runs, horizon, n_angles)
        ``errors[r, j]``: predicted minus true angles ``j + 1`` samples after start ``r``.
    """
    step = _batch_step(predictor)
    n_steps = traj.inputs.shape[1]
    if horizon > n_steps:
        raise ValueError(f"horizon {horizon} exceeds the trajectory length {n_steps}")
    starts = np.arange(0, n_steps - horizon + 1, stride)
    n_x = traj.states.shape[-1]
    n = n_x // 2
    x = traj.states[:, starts].reshape(-1, n_x)
    errors = np.empty((len(x), horizon, n))
    for j in range(horizon):
        u = traj.inputs[:, starts + j].reshape(-1, traj.inputs.shape[-1])
        x = step(x, u)
        errors[:, j] = x[:, :n] - traj.states[:, starts + j + 1, :n].reshape(-1, n)
    return errors


def evaluate(
    predictor: Predictor, traj: Trajectories, config: ValidationConfig | None = None
) -> dict:
    """Accuracy per angle in degrees.

    Returns
    -------
    dict
        ``{"free_run_steps": N, "long_free_run_s": T, "long_free_run_steps": L,
        "n_samples": ..., "angles": {"th1": {"one_step_rmse_deg", "free_run_rmse_deg",
        "free_run_max_deg", "long_free_run_max_deg"}, "th2": {...}}}`` (one entry per
        angle label); the free run has N samples (the NMPC horizon), the long one T seconds.
    """
    config = ValidationConfig() if config is None else config
    long_steps = round(config.long_horizon / traj.dt)
    one = np.rad2deg(free_run(predictor, traj, 1, 1))[:, 0]
    short = np.rad2deg(free_run(predictor, traj, config.horizon, config.stride))
    long = np.rad2deg(free_run(predictor, traj, long_steps, config.stride))
    angles = {}
    for i, name in enumerate(angle_labels(predictor)):
        angles[name] = {
            "one_step_rmse_deg": float(np.sqrt(np.mean(one[:, i] ** 2))),
            "free_run_rmse_deg": float(np.sqrt(np.mean(short[..., i] ** 2))),
            "free_run_max_deg": float(np.max(np.abs(short[..., i]))),
            "long_free_run_max_deg": float(np.max(np.abs(long[..., i]))),
        }
    return {
        "free_run_steps": config.horizon,
        "long_free_run_s": config.long_horizon,
        "long_free_run_steps": long_steps,
        "stride": config.stride,
        "n_samples": int(traj.n_samples),
        "n_trajectories": int(traj.inputs.shape[0]),
        "angles": angles,
    }


def plot_free_run(
    predictor: Predictor,
    traj: Trajectories,
    out_dir: str | Path,
    duration: float = 10.0,
    index: int = 0,
    label: str = "FCC",
) -> list[Path]:
    """Paper figs 3 and 4: free-run angles of the predictor vs the plant, and their errors.

    The predictor runs from the plant's initial state under the held-out torques
    of trajectory ``index`` for ``duration`` seconds, never reset.
    """
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    n = min(traj.inputs.shape[1], round(duration / traj.dt))
    truth = traj.states[index, : n + 1]
    inputs = traj.inputs[index, :n]
    pred = predictor.simulate(truth[0], inputs)
    t = np.arange(n + 1) * traj.dt
    deg = np.rad2deg
    paths = []

    names = angle_labels(predictor)
    fig = Figure(figsize=(9.5, 2.2 * (len(names) + 1) + 0.4))
    axes = fig.subplots(len(names) + 1, 1, sharex=True)
    for i, name in enumerate(names):
        axes[i].plot(t, deg(truth[:, i]), "k-", lw=1.5, label="plant")
        axes[i].plot(t, deg(pred[:, i]), "r--", lw=1.2, label=f"{label} free run")
        axes[i].set_ylabel(f"{name} (deg)")
        axes[i].grid(alpha=0.3)
        axes[i].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    for j, name in enumerate(predictor.input_labels):
        axes[-1].step(t[:-1], inputs[:, j], where="post", label=name)
    axes[-1].set_ylabel("torque (N m)")
    axes[-1].set_xlabel("time (s)")
    axes[-1].grid(alpha=0.3)
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(f"{label} vs plant on a held-out torque sequence (free run, never reset)")
    fig.tight_layout()
    paths.append(out_dir / "validation_response.png")
    fig.savefig(paths[-1], dpi=110)

    fig = Figure(figsize=(8, 1.6 * len(names) + 1.8))
    axes = fig.subplots(len(names), 1, sharex=True)
    for i, name in enumerate(names):
        axes[i].plot(t, deg(pred[:, i] - truth[:, i]), "b-", lw=1)
        axes[i].set_ylabel(f"{name} error (deg)")
        axes[i].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{label} free-run angle error (prediction - plant)")
    fig.tight_layout()
    paths.append(out_dir / "validation_error.png")
    fig.savefig(paths[-1], dpi=110)
    return paths


def validate(
    predictor: Predictor,
    traj: Trajectories,
    out_dir: str | Path,
    config: ValidationConfig | None = None,
    extra: dict | None = None,
) -> dict:
    """Write ``validation.json`` and the two figures into ``out_dir``; return the report."""
    config = ValidationConfig() if config is None else config
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = evaluate(predictor, traj, config)
    if extra:
        report.update(extra)
    figures = plot_free_run(predictor, traj, out_dir, config.figure_duration)
    report["figures"] = [p.name for p in figures]
    write_json(out_dir / "validation.json", report)
    logger.info("validation written to %s", out_dir)
    return report


def closed_loop_trajectories(duration: float = 20.0, faults: tuple[bool, ...] = (False, True)):
    """Closed-loop trajectories of the plant: analytic-model NMPC (IPOPT, ``tuned``
    preset) on the paper profile, without and with the 50 % tau1 fault at 8 s.

    The inputs are the torques delivered at the joints (the commands through the
    faults), so a predictor driven by them with healthy gains sees what the plant
    saw. These are the fast, large torque transients (20 N m per sample, up to
    the actuator bounds) that the open-loop data design rarely produces
    (``docs/fcc.md``, "Closed loop").

    Returns
    -------
    Trajectories
        One trajectory per entry of ``faults``.
    """
    from toolbox.config import ControllerConfig, ExperimentConfig
    from toolbox.experiment import run_experiment
    from toolbox.models.faults import delivered_torques
    from toolbox.presets import PAPER_FAULT, PRESETS

    states, inputs, dt = [], [], None
    for fault in faults:
        config = ExperimentConfig(
            duration=duration,
            faults=(PAPER_FAULT,) if fault else (),
            controller=ControllerConfig(
                predictor="analytic", optimizer="ipopt", nmpc=PRESETS["tuned"]
            ),
        )
        result = run_experiment(config)
        states.append(result.states)
        inputs.append(delivered_torques(config.faults, result.time, result.inputs))
        dt = float(result.facts.dt)
    return Trajectories(np.stack(states), np.stack(inputs), dt)
