"""Build components from a config and run the closed loop."""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers.adaptive import Adaptive
from toolbox.controllers.base import Controller
from toolbox.controllers.lqr import LQR
from toolbox.controllers.nmpc import NMPC
from toolbox.controllers.optimizers import Bobyqa, Ipopt, Optimizer, Sqp
from toolbox.controllers.robust import Robust, RobustSettings
from toolbox.models.base import Plant
from toolbox.models.robot_arm import RobotArm2DOF
from toolbox.predictors.analytic import AnalyticPredictor
from toolbox.predictors.base import Predictor
from toolbox.references import StepReference
from toolbox.result import Result


def build_plant(config: ExperimentConfig) -> Plant:
    p = config.plant
    return RobotArm2DOF(p.params, dt=p.dt, faults=config.faults, n_substeps=p.n_substeps)


def build_predictor(config: ExperimentConfig, plant: Plant) -> Predictor:
    c = config.controller
    if c.predictor == "analytic":
        return AnalyticPredictor(plant, n_substeps=c.analytic.n_substeps)
    from toolbox.predictors.fcc import FCCPredictor

    try:
        if c.fcc.model == "pretrained":
            predictor = FCCPredictor.pretrained()
        else:
            predictor = FCCPredictor.load(c.fcc.model)
    except (OSError, ValueError) as err:
        raise ConfigError("controller.fcc.model", str(err)) from None
    if abs(predictor.dt - plant.dt) > 1e-12:
        raise ConfigError(
            "controller.fcc.model",
            f"network was trained at dt = {predictor.dt} s but plant.dt = {plant.dt} s",
        )
    return predictor


def build_optimizer(config: ExperimentConfig) -> Optimizer:
    c = config.controller
    if c.optimizer == "sqp":
        return Sqp(c.sqp)
    return Bobyqa(c.bobyqa) if c.optimizer == "bobyqa" else Ipopt(c.ipopt)


def build_controller(config: ExperimentConfig, plant: Plant) -> Controller:
    """The controller stack the config describes, built once."""
    c = config.controller
    if c.type == "lqr":
        if c.wrappers:
            raise ConfigError("controller.wrappers", "the fault-tolerant wrappers need type: nmpc")
        try:
            return LQR(plant, c.lqr)
        except ConfigError as err:
            raise err.within("controller.lqr") from None
    predictor = build_predictor(config, plant)
    try:
        controller = NMPC(predictor, build_optimizer(config), c.nmpc, plant.output_index)
    except ConfigError as err:
        raise err.within("controller.nmpc") from None
    for i, settings in enumerate(c.wrappers):
        wrapper = Robust if isinstance(settings, RobustSettings) else Adaptive
        try:
            controller = wrapper.from_settings(controller, settings)
        except ValueError as err:
            raise ConfigError(f"controller.wrappers[{i}]", str(err)) from None
    return controller


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: StepReference,
    duration: float,
    x0=None,
    progress: bool = False,
    meta: dict | None = None,
) -> Result:
    """Simulate ``duration`` s of the loop and return the :class:`Result`.

    Each sample k: the controller gets the measured state x(k) and the
    references r(k), ..., r(k + preview), returns the torque, and the plant
    holds it for one sample.
    """
    dt = plant.dt
    n = int(round(duration / dt))
    preview = controller.preview
    refs = reference.sample(np.arange(n + preview + 1) * dt)
    x = plant.reset(x0)
    controller.reset(x)
    states, inputs, gains = [x], [], []
    records: dict[str, list] = {}
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=(meta or {}).get("name", "run"), unit="step", leave=False)
    for k in steps:
        gains.append(plant.actuator_gains())
        start = time.perf_counter()
        u, solution = controller.step(x, refs[k : k + preview + 1])
        step_time = time.perf_counter() - start
        x = plant.step(u)
        states.append(x)
        inputs.append(u)
        row = {
            "step_time": step_time,
            "solve_time": solution.solve_time,
            "cost": solution.cost,
            "success": solution.success,
            "status": solution.status,
            "n_evals": solution.n_evals,
            "n_solves": solution.n_solves,
            **controller.diagnostics(),
        }
        for key, value in row.items():
            records.setdefault(key, []).append(value)
    info = {
        "labels": {
            "states": list(plant.state_labels),
            "inputs": list(plant.input_labels),
            "outputs": list(plant.output_labels),
        },
        "output_index": list(plant.output_index),
        "step_samples": reference.step_samples(dt).tolist(),
        "chi_shift": preview,
        "dt": dt,
        "controller": repr(controller),
        "versions": versions(),
        **(meta or {}),
    }
    return Result(
        time=np.arange(n + 1) * dt,
        states=np.array(states),
        inputs=np.array(inputs).reshape(n, plant.n_u),
        references=refs[: n + 1],
        actuator_gains=np.array(gains).reshape(n, plant.n_u),
        stats={k: np.array(v) for k, v in records.items()},
        events=controller.events(),
        meta=info,
    )


def run_experiment(config: ExperimentConfig, progress: bool = False) -> Result:
    """Build everything from ``config`` and run it."""
    plant = build_plant(config)
    controller = build_controller(config, plant)
    meta = {"name": config.name, "config": config.to_dict()}
    result = run_closed_loop(
        plant,
        controller,
        config.reference,
        config.duration,
        x0=np.asarray(config.plant.initial_state),
        progress=progress,
        meta=meta,
    )
    if config.chi_shift is not None:
        result.meta["chi_shift"] = config.chi_shift
    return result


def load_and_run(path: str | Path, duration: float | None = None, progress: bool = False):
    """Load a YAML config (optionally overriding the duration) and run it."""
    config = ExperimentConfig.from_yaml(path)
    if duration is not None:
        config = config.replace(duration=duration)
    return config, run_experiment(config, progress=progress)


def versions() -> dict[str, str]:
    """Versions of Python, the toolbox and its numeric dependencies."""
    import casadi
    import nlopt

    import toolbox

    return {
        "python": platform.python_version(),
        "toolbox": toolbox.__version__,
        "numpy": np.__version__,
        "casadi": casadi.__version__,
        "nlopt": nlopt.__version__,
    }
