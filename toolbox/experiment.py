"""Build components from a config through the registry and run the closed loop."""

from __future__ import annotations

import inspect
import platform
import re
import time
from pathlib import Path

import numpy as np

from toolbox import registry
from toolbox.config import ExperimentConfig, lookup
from toolbox.config_loader import ConfigError
from toolbox.controllers.adaptive import AdaptiveSettings, Monitor, bind_diagnosers
from toolbox.controllers.base import Controller
from toolbox.controllers.lqr import LQR, LQRSettings
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import Optimizer
from toolbox.diagnosers import build_diagnoser
from toolbox.estimators import Estimator
from toolbox.measurement import Measurement, SensorFault
from toolbox.models.base import Plant
from toolbox.predictors.base import Predictor
from toolbox.references import StepReference
from toolbox.result import Result


def build_plant(config: ExperimentConfig) -> Plant:
    """The plant with its faults, checked against the initial state, reference and sensors.

    Sensor faults (:class:`~toolbox.measurement.SensorFault`) are not the
    plant's: they go to :func:`build_measurement`.
    """
    registry.load_plugins(config.plugins, config.base_dir)
    p = config.plant
    entry = lookup("plants", p.type, "plant.type")
    plant_faults = [i for i, f in enumerate(config.faults) if not isinstance(f, SensorFault)]
    faults = tuple(config.faults[i] for i in plant_faults)
    options = {"dt": p.dt, "faults": faults, "n_substeps": p.n_substeps}
    if "base_dir" in inspect.signature(entry.factory).parameters:  # for relative file names
        options["base_dir"] = Path(config.base_dir) if config.base_dir else None
    try:
        plant = entry.factory(p.params, **options)
    except ConfigError as err:
        raise _renumbered(err, plant_faults) from None
    except ValueError as err:
        raise ConfigError("plant", str(err)) from None
    initial_state(config, plant)
    try:
        config.reference.check(plant)
    except ConfigError as err:
        raise err.within("reference") from None
    build_measurement(config, plant)
    return plant


def _renumbered(err: ConfigError, positions: list[int]) -> ConfigError:
    """``err`` with ``faults[j]`` (j-th of a sub-list) renamed to its place in the config."""
    match = re.fullmatch(r"faults\[(\d+)\](.*)", err.path)
    if match is None or int(match[1]) >= len(positions):
        return err
    return ConfigError(f"faults[{positions[int(match[1])]}]{match[2]}", err.message)


def build_measurement(config: ExperimentConfig, plant: Plant) -> Measurement | None:
    """The sensors of ``plant.measurement`` with the sensor faults; None without either.

    Without ``plant.measurement`` but with sensor faults, the sensors read the
    full state without noise. ConfigError at ``plant.measurement.<key>`` or
    ``faults[i].sensor``.
    """
    positions = [i for i, f in enumerate(config.faults) if isinstance(f, SensorFault)]
    settings = config.plant.measurement
    if settings is None and not positions:
        return None
    try:
        return Measurement(plant, settings, [config.faults[i] for i in positions])
    except ConfigError as err:
        if err.path.startswith("faults["):
            raise _renumbered(err, positions) from None
        raise err.within("plant.measurement") from None


def build_estimator(
    config: ExperimentConfig, plant: Plant, controller: Controller, measurement: Measurement | None
) -> Estimator | None:
    """The registered ``controller.estimator`` on the controller's prediction model, or None.

    A controller without one (``lqr``) gets the config's ``controller.predictor``.
    """
    settings = config.controller.estimator
    if settings is None:
        return None
    predictor = controller.predictor or build_predictor(config, plant)
    entry = registry.get("estimators", registry.name_of("estimators", type(settings)))
    try:
        return entry.factory(settings, predictor, measurement or Measurement(plant))
    except ConfigError as err:
        raise err.within("controller.estimator") from None


def loop_options(config: ExperimentConfig, plant: Plant, controller: Controller) -> dict:
    """Keyword arguments of :func:`run_closed_loop` for the config's sensors, estimator, delay."""
    measurement = build_measurement(config, plant)
    estimator = build_estimator(config, plant, controller, measurement)
    try:
        bind_diagnosers(controller, estimator)
    except ConfigError as err:
        raise err.within("controller.estimator") from None
    return {"measurement": measurement, "estimator": estimator, "delay": config.controller.delay}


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
        options = {}
        if "plant" in inspect.signature(entry.factory).parameters:  # a model-based diagnoser
            options["plant"] = plant
        try:
            controller = entry.factory(controller, settings, **options)
        except ConfigError as err:
            raise err.within(key) from None
        except ValueError as err:
            raise ConfigError(key, str(err)) from None
    if c.diagnoser is not None:  # reports only
        own = [i for i, w in enumerate(c.wrappers) if isinstance(w, AdaptiveSettings)]
        if own:
            raise ConfigError(
                "controller.diagnoser",
                f"controller.wrappers[{own[0]}] has its own diagnoser, which takes precedence; "
                "set it there (its diagnoser key) and remove this one",
            )
        diagnoser = build_diagnoser(c.diagnoser, plant, controller, "controller.diagnoser")
        controller = Monitor(controller, diagnoser)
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
            input_delay=1 if config.controller.delay == "one_sample" else 0,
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
    measurement: Measurement | None = None,
    estimator: Estimator | None = None,
    delay: str = "none",
) -> Result:
    """Simulate ``duration`` s of the loop and return the :class:`Result`.

    Each sample k: the sensors read y(k) from the true state x(k) (without a
    ``measurement``, y(k) = x(k)); the ``estimator``, if any, turns y(k) and the
    input applied since the last sample into the estimate; the controller gets
    the estimate (else y(k)) and the references r(k), ..., r(k + preview) and
    returns the torque, and the plant holds it for one sample (with
    ``delay="one_sample"``: the torque computed at k - 1, zero at k = 0; a
    controller built for it, ``NMPC(input_delay=1)``, plans for it, any other
    is not told).

    ``stats`` then records ``measurement`` (y(k)), the estimator's diagnostics
    (``estimate``, ``estimate_cov``, ``gain_ekf``) and ``estimator_time`` (s),
    and with a delay ``computed_input``; ``inputs`` are the applied torques.
    """
    if delay not in ("none", "one_sample"):
        raise ValueError(f"delay must be 'none' or 'one_sample', got {delay!r}")
    planned = getattr(controller.unwrapped, "input_delay", 0)  # samples the controller plans for
    if planned and delay != "one_sample":
        raise ValueError(
            f"the controller plans for a {planned}-sample input delay, the loop has none"
        )
    if measurement is not None and estimator is None and measurement.n_y != plant.n_x:
        raise ValueError("the sensors do not read the full state: an estimator is needed")
    dt = plant.dt
    n = int(round(duration / dt))
    preview = controller.preview
    refs = reference.sample(np.arange(n + preview + 1) * dt)
    x = plant.reset(x0)
    if measurement is not None:
        measurement.reset()
    if estimator is not None:
        estimator.reset(x)  # the prior mean: the known initial state
    controller.reset(x)
    states, inputs, gains = [x], [], []
    records: dict[str, list] = {}
    held, applied = np.zeros(plant.n_u), None  # the delayed input; the one applied last sample
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=(meta or {}).get("name", "run"), unit="step", leave=False)
    for k in steps:
        gains.append(plant.actuator_gains())
        loop: dict = {}
        seen = x
        if measurement is not None:
            seen = loop["measurement"] = measurement.measure(x, k * dt)
        plan_params = None
        if estimator is not None:
            start = time.perf_counter()
            seen = estimator.update(seen, applied, controller.model_params())
            plan_params = estimator.plan_params(controller.model_params())
            loop["estimator_time"] = time.perf_counter() - start
            loop.update(estimator.diagnostics())
        start = time.perf_counter()
        if plan_params is None:
            u, solution = controller.step(seen, refs[k : k + preview + 1])
        else:  # Controller.step, planning with the estimator's parameters
            controller.observe(seen)
            solution = controller.solve(seen, refs[k : k + preview + 1], plan_params)
            u = controller.commit(solution)
        step_time = time.perf_counter() - start
        if delay == "one_sample":
            loop["computed_input"] = u
            u, held = held, np.asarray(u, float).copy()
        applied = np.asarray(u, float)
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
        if "gain_ekf" in loop and plan_params is not None and "gain_hat" not in row:
            row["gain_hat"] = loop["gain_ekf"]  # the gains the controller plans with
        row.update(loop)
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
        "chi_shift": preview - planned,  # the horizon: the plant's input moves this early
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


def run_config(
    config: ExperimentConfig,
    plant: Plant,
    controller: Controller,
    duration: float | None = None,
    progress: bool = False,
    meta: dict | None = None,
    **loop,
) -> Result:
    """Run ``controller`` on ``plant`` as ``config`` says: its reference, duration (s; or
    ``duration``), initial state, sensors, estimator and delay (``loop`` overrides those
    keyword arguments of :func:`run_closed_loop`); with the config's ``chi_shift``."""
    result = run_closed_loop(
        plant,
        controller,
        config.reference,
        config.duration if duration is None else duration,
        x0=initial_state(config, plant),
        progress=progress,
        meta=meta,
        **{**loop_options(config, plant, controller), **loop},
    )
    if config.chi_shift is not None:
        result.meta["chi_shift"] = config.chi_shift
    return result


def run_experiment(config: ExperimentConfig, progress: bool = False) -> Result:
    """Build everything from ``config`` and run it."""
    plant = build_plant(config)
    controller = build_controller(config, plant)
    meta = {"name": config.name, "config": config.to_dict()}
    return run_config(config, plant, controller, progress=progress, meta=meta)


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
