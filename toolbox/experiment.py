"""Build components from a config through the registry and run the closed loop."""

from __future__ import annotations

import inspect
import platform
import time
from pathlib import Path

import numpy as np

from toolbox import registry
from toolbox.config import ExperimentConfig, lookup
from toolbox.config_loader import ConfigError
from toolbox.controllers.base import Controller
from toolbox.controllers.lqr import LQR, LQRSettings
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import Optimizer
from toolbox.models.base import Plant
from toolbox.predictors.base import Predictor
from toolbox.references import StepReference
from toolbox.result import Result


def build_plant(config: ExperimentConfig) -> Plant:
    """The plant with its faults, checked against the initial state and the reference."""
    registry.load_plugins(config.plugins, config.base_dir)
    p = config.plant
    entry = lookup("plants", p.type, "plant.type")
    options = {"dt": p.dt, "faults": config.faults, "n_substeps": p.n_substeps}
    if "base_dir" in inspect.signature(entry.factory).parameters:  # for relative file names
        options["base_dir"] = Path(config.base_dir) if config.base_dir else None
    try:
        plant = entry.factory(p.params, **options)
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError("plant", str(err)) from None
    initial_state(config, plant)
    try:
        config.reference.check(plant)
    except ConfigError as err:
        raise err.within("reference") from None
    return plant


def initial_state(config: ExperimentConfig, plant: Plant) -> np.ndarray:
    """``plant.initial_state`` (zeros if None), shape (n_x,); ConfigError if the size is wrong."""
    x0 = config.plant.initial_state
    if x0 is None:
        return np.zeros(plant.n_x)
    if len(x0) != plant.n_x:
        labels = ", ".join(plant.state_labels)
        raise ConfigError(
            "plant.initial_state", f"expected {plant.n_x} values ({labels}), got {len(x0)}"
        )
    return np.asarray(x0, float)


def build_predictor(config: ExperimentConfig, plant: Plant) -> Predictor:
    """The registered predictor ``controller.predictor`` with its options block."""
    c = config.controller
    entry = lookup("predictors", c.predictor, "controller.predictor")
    base_dir = Path(config.base_dir) if config.base_dir else None
    try:
        return entry.factory(c.block(c.predictor), plant, base_dir)
    except ConfigError as err:
        raise err.within(f"controller.{c.predictor}") from None


def build_optimizer(config: ExperimentConfig) -> Optimizer:
    """The registered optimizer ``controller.optimizer`` with its options block."""
    c = config.controller
    entry = lookup("optimizers", c.optimizer, "controller.optimizer")
    try:
        return entry.factory(c.block(c.optimizer))
    except ConfigError as err:
        raise err.within(f"controller.{c.optimizer}") from None


def build_controller(config: ExperimentConfig, plant: Plant) -> Controller:
    """The controller stack the config describes, built once."""
    registry.load_plugins(config.plugins, config.base_dir)
    c = config.controller
    controller = lookup("controllers", c.type, "controller.type").factory(config, plant)
    for i, settings in enumerate(c.wrappers):
        key = f"controller.wrappers[{i}]"
        entry = lookup("wrappers", registry.name_of("wrappers", type(settings)), f"{key}.type")
        try:
            controller = entry.factory(controller, settings)
        except ConfigError as err:
            raise err.within(key) from None
        except ValueError as err:
            raise ConfigError(key, str(err)) from None
    return controller


def build_nmpc(config: ExperimentConfig, plant: Plant) -> NMPC:
    """Controller factory of ``nmpc``: the registered predictor and optimizer."""
    predictor = build_predictor(config, plant)
    optimizer = build_optimizer(config)
    try:
        return NMPC(
            predictor,
            optimizer,
            config.controller.nmpc,
            output_index=plant.output_index,
            input_limits=plant.input_limits,
            time_budget=config.controller.time_budget,
        )
    except ConfigError as err:
        raise err.within("controller.nmpc") from None


def build_lqr(config: ExperimentConfig, plant: Plant) -> LQR:
    """Controller factory of ``lqr`` (no predictor, no optimizer, no wrappers)."""
    if config.controller.wrappers:
        raise ConfigError("controller.wrappers", "the fault-tolerant wrappers need type: nmpc")
    try:
        return LQR(plant, config.controller.lqr, input_limits=plant.input_limits)
    except ConfigError as err:
        raise err.within("controller.lqr") from None


NMPC_ENTRY = registry.Entry(build_nmpc, NMPCSettings)
LQR_ENTRY = registry.Entry(build_lqr, LQRSettings)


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
        x0=initial_state(config, plant),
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
