"""Assemble a run from a config (:func:`assemble` -> :class:`Rig`) and run the closed loop.

A :class:`Rig` holds the loop's parts, each built once: the plant with its
actuator faults, the sensors (measurement and sensor faults: an observation
stage beside the plant), the controller stack (an :class:`Estimated` stage when
the config has an estimator, an :class:`InputDelay` stage with a one-sample
delay, the fault-tolerant wrappers, the controller) and the reference.
:func:`run_closed_loop` runs any rig, however it was assembled.
"""

from __future__ import annotations

import dataclasses
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox import registry
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import codegen
from toolbox.controllers.adaptive import AdaptiveSettings, Monitor, bind_diagnosers
from toolbox.controllers.base import Controller, layers
from toolbox.controllers.delayed import InputDelay
from toolbox.controllers.estimated import Estimated
from toolbox.diagnosers import build_diagnoser
from toolbox.measurement import Measurement
from toolbox.metrics import MetricsSettings
from toolbox.models.base import Plant
from toolbox.models.faults import SensorFault
from toolbox.plant_config import build_plant
from toolbox.references import segment_samples, tool_signals
from toolbox.result import Result, RunFacts


@dataclass
class Rig:
    """The parts of one closed loop.

    Attributes
    ----------
    plant : Plant
        The simulated plant with its actuator faults.
    controller : Controller
        The whole controller stack; it gets the readings (the true state
        without ``sensors``).
    reference : reference
        Any reference (``sample(t)`` -> (n, n_y) rad, ``step_samples(dt)``).
    sensors : Measurement or None
        What the controller reads, y = sensors(x, t); None: the exact state.
    x0 : ndarray (n_x,) or None
        Initial state; the plant's default (zeros) if None.
    name : str
        Label of the run.
    faults : tuple or None
        The run's faults as given, for its facts; default the plant's and the sensors'.
    scenario : dict or None
        The campaign scenario, for the facts.
    chi_shift : int or None
        Chi interval shift, samples; default the controller's preview less its planned delay.
    recovery_band_deg, tracking_band_deg : float
        FTC recovery band and tracking-metric band, deg.
    tool_band_mm : float
        End-effector recovery band, mm.
    config : dict or None
        The resolved config the rig was assembled from.
    build : dict
        Build record (``build_s``, ``compiled``, ``default_estimator``), for the facts.

    Raises
    ------
    ValueError
        If the sensors do not read the full state and no estimator stage is in
        the stack, or the controller plans for an input delay the stack does not have.
    """

    plant: Plant
    controller: Controller
    reference: Any
    sensors: Measurement | None = None
    x0: np.ndarray | None = None
    name: str = "run"
    faults: tuple | None = None
    scenario: dict | None = None
    chi_shift: int | None = None
    recovery_band_deg: float = 1.0
    tracking_band_deg: float = 2.0
    tool_band_mm: float = 5.0
    config: dict | None = None
    build: dict = field(default_factory=dict)

    def __post_init__(self):
        stages = {type(layer) for layer in layers(self.controller)}
        if self.sensors is not None and self.sensors.n_y != self.plant.n_x:
            if Estimated not in stages:
                raise ValueError("the sensors do not read the full state: an estimator is needed")
        if self.controller.unwrapped.input_delay and InputDelay not in stages:
            raise ValueError(
                f"the controller plans for a {self.controller.unwrapped.input_delay}-sample "
                "input delay, the loop has none"
            )

    def reset(self) -> np.ndarray:
        """Start a run: the plant from ``x0``, the sensors' noise from its seed, the
        controller from the initial state; returns that state (n_x,)."""
        x = self.plant.reset(self.x0)
        if self.sensors is not None:
            self.sensors.reset()
        self.controller.reset(x)
        return x

    def references(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The references r(0), ..., r(n + preview), (n + preview + 1, n_y) rad, and what
        the controller previews of them: the same, with the reference velocities
        (rad/s) as more columns when it tracks them, or the tool's reference position
        (m) when it tracks a frame."""
        times = np.arange(n + self.controller.preview + 1) * self.plant.dt
        refs = self.reference.sample(times)
        if self.controller.tool_frame is not None:
            seen = [refs, self.reference.tool_sample(times)]
            rotation = self.reference.tool_rotation()
            if rotation is not None:  # column by column, as the NMPC reads it
                seen.append(np.tile(rotation.ravel(order="F"), (len(times), 1)))
            return refs, np.hstack(seen)
        if not self.controller.reference_velocities:
            return refs, refs
        return refs, np.hstack([refs, self.reference.velocity(times)])

    def facts(self, duration: float) -> RunFacts:
        """The facts of a run of this rig that lasted ``duration`` s."""
        plant, controller = self.plant, self.controller
        faults = self.faults
        if faults is None:
            faults = plant.faults + (self.sensors.faults if self.sensors is not None else ())
        shift = self.chi_shift
        if shift is None:  # the horizon: the plant's input moves this early
            shift = controller.preview - controller.unwrapped.input_delay
        return RunFacts(
            name=self.name,
            dt=plant.dt,
            labels={
                "states": list(plant.state_labels),
                "inputs": list(plant.input_labels),
                "outputs": list(plant.output_labels),
            },
            output_index=tuple(int(i) for i in plant.output_index),
            step_samples=tuple(int(k) for k in segment_samples(self.reference, duration, plant.dt)),
            chi_shift=int(shift),
            controller=repr(controller),
            faults=tuple(faults),
            reference=self.reference,
            scenario=self.scenario,
            build=dict(self.build),
            versions=versions(),
            recovery_band_deg=self.recovery_band_deg,
            tracking_band_deg=self.tracking_band_deg,
            output_limits=_limits_facts(controller.unwrapped.limits_),
            position_limits=_limits_facts(plant.position_limits),
            tool_band_mm=self.tool_band_mm,
            config=self.config,
        )


def assemble(config: ExperimentConfig, controller: Controller | None = None) -> Rig:
    """The rig ``config`` describes, each part built once; errors name their config key.

    ``controller``: a stack assembled before from a config with the same
    ``plant`` and ``controller`` sections (a campaign reuses it between runs;
    each run resets it).
    """
    plant = build_plant(config.plant, config.faults, config.base_dir)
    x0 = initial_state(config, plant)
    try:
        config.reference.check(plant)
    except ConfigError as err:
        raise err.within("reference") from None
    reference = config.reference
    if reference.frame is not None:  # a rest posture, a path placed where the run starts
        q0 = x0[list(plant.output_index)]
        position0 = np.asarray(plant.frame_position(reference.frame)(q0)).ravel()
        reference = reference.at_start(q0, position0)
    sensors = build_sensors(config, plant)
    build_start = time.perf_counter()
    with codegen.recording() as compiled:
        if controller is None:
            controller = build_stack(config, plant, sensors)
        controller.build()
    build = {"build_s": time.perf_counter() - build_start, "compiled": compiled}
    if config.controller.default_estimator:  # not silent: the facts say it was a default
        build["default_estimator"] = "ekf"
    scoring = config.metrics or MetricsSettings()
    try:
        return Rig(
            plant, controller, reference, sensors=sensors, x0=x0, name=config.name,
            faults=config.faults, chi_shift=config.chi_shift,
            recovery_band_deg=scoring.recovery_band_deg,
            tracking_band_deg=scoring.tracking_band_deg,
            tool_band_mm=scoring.tool_band_mm,
            config=config.to_dict(), build=build,
        )  # fmt: skip
    except ValueError as err:
        raise ConfigError("controller", str(err)) from None


def build_sensors(config: ExperimentConfig, plant: Plant) -> Measurement | None:
    """The sensors of ``plant.measurement`` with the sensor faults; None without either.

    Without ``plant.measurement`` but with sensor faults, the sensors read the
    full state without noise. ConfigError at ``plant.measurement.<key>`` or
    ``faults[i].sensor``.
    """
    settings = config.plant.measurement
    if settings is None and not any(isinstance(f, SensorFault) for f in config.faults):
        return None
    try:
        return Measurement(plant, settings, config.faults)
    except ConfigError as err:
        if err.path.startswith("faults["):
            raise
        raise err.within("plant.measurement") from None


def build_stack(
    config: ExperimentConfig, plant: Plant, sensors: Measurement | None = None
) -> Controller:
    """The controller stack: controller, wrappers (innermost first), delay, estimator.

    The estimator reads ``sensors`` (default: the full state without noise).
    """
    c = config.controller
    ctx = registry.BuildContext(base_dir=_folder(config), plant=plant, config=config)
    predictor = _built("predictors", c.block(c.predictor), ctx, f"controller.{c.predictor}")
    optimizer = _built("optimizers", c.block(c.optimizer), ctx, f"controller.{c.optimizer}")
    ctx = dataclasses.replace(ctx, predictor=predictor, optimizer=optimizer)
    controller = _built("controllers", c.block(c.type), ctx, f"controller.{c.type}")
    for i, settings in enumerate(c.wrappers):
        inner = dataclasses.replace(ctx, inner=controller)
        controller = _built("wrappers", settings, inner, f"controller.wrappers[{i}]")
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
    if c.delay == "one_sample":
        controller = InputDelay(controller)
    estimator = None
    if c.estimator is not None:
        sensing = dataclasses.replace(
            ctx, predictor=controller.predictor or predictor, sensors=sensors or Measurement(plant)
        )
        estimator = _built("estimators", c.estimator, sensing, "controller.estimator")
    try:
        bind_diagnosers(controller, estimator)  # diagnoser: ekf reads the loop's EKF
    except ConfigError as err:
        raise err.within("controller.estimator") from None
    return controller if estimator is None else Estimated(controller, estimator)


def _built(role: str, settings, ctx: registry.BuildContext, key: str):
    """``registry.build`` with errors named after the settings block ``key``."""
    try:
        return registry.build(role, settings, ctx)
    except ConfigError as err:
        raise err.within(key) from None
    except ValueError as err:
        raise ConfigError(key, str(err)) from None


def _folder(config: ExperimentConfig) -> Path | None:
    return Path(config.base_dir) if config.base_dir else None


def initial_state(config: ExperimentConfig, plant: Plant) -> np.ndarray:
    """``plant.initial_state`` (zeros if None), shape (n_x,); ConfigError if the size is
    wrong or a value is outside the plant's ``state_limits`` (a URDF arm's joint range)."""
    x0 = config.plant.initial_state
    if x0 is None:
        x0 = np.zeros(plant.n_x)
    if len(x0) != plant.n_x:
        labels = ", ".join(plant.state_labels)
        raise ConfigError(
            "plant.initial_state", f"expected {plant.n_x} values ({labels}), got {len(x0)}"
        )
    x0 = np.asarray(x0, float)
    lower, upper = plant.state_limits
    outside = np.flatnonzero((x0 < lower) | (x0 > upper))
    if outside.size:
        i = outside[0]
        default = (
            " (the default initial state is zeros)" if config.plant.initial_state is None else ""
        )
        raise ConfigError(
            f"plant.initial_state[{i}]",
            f"{plant.state_labels[i]} = {x0[i]} is outside its limits "
            f"[{lower[i]}, {upper[i]}]{default}",
        )
    return x0


def run_closed_loop(rig: Rig, duration: float, progress: bool = False) -> Result:
    """Simulate ``duration`` s of the rig's loop and return the :class:`Result`.

    Each sample k: the sensors read y(k) from the true state x(k) (y = x
    without sensors), the controller stack takes y(k) and the references
    r(k), ..., r(k + preview) and returns the input, and the plant holds it
    for one sample. ``stats["step_time"]`` is the whole decision (estimator,
    wrappers, solve), s; with sensors ``stats["measurement"]`` holds y(k).
    """
    plant, controller, sensors = rig.plant, rig.controller, rig.sensors
    n, preview = int(round(duration / plant.dt)), controller.preview
    refs, seen = rig.references(n)
    x = rig.reset()
    states, inputs, gains, records = [x], [], [], {}
    for k in _progress(range(n), progress, rig.name):
        gains.append(plant.actuator_gains())
        y = x if sensors is None else sensors.measure(x, k * plant.dt)
        start = time.perf_counter()
        u, solution = controller.step(y, seen[k : k + preview + 1])
        row = {"step_time": time.perf_counter() - start, **solution.stats()}
        row.update(controller.diagnostics())
        if sensors is not None:
            row["measurement"] = y
        x = plant.step(u)
        states.append(x)
        inputs.append(u)
        for key, value in row.items():
            records.setdefault(key, []).append(value)
    time_s, states = np.arange(n + 1) * plant.dt, np.array(states)
    return Result(
        time=time_s,
        states=states,
        inputs=np.array(inputs).reshape(n, plant.n_u),
        references=refs[: n + 1],
        actuator_gains=np.array(gains).reshape(n, plant.n_u),
        stats={k: np.array(v) for k, v in records.items()},
        events=controller.events(),
        facts=rig.facts(duration),
        **tool_signals(rig.reference, plant, time_s, states),
    )


def _progress(steps: range, shown: bool, name: str):
    if not shown:
        return steps
    from tqdm import tqdm

    return tqdm(steps, desc=name, unit="step", leave=False)


def _limits_facts(limits) -> dict | None:
    """The soft limits an NMPC keeps, as lists in deg and deg/s (None where none), or None."""
    if limits is None or not np.isfinite(np.concatenate(limits)).any():
        return None
    keys = ("lower_deg", "upper_deg", "speed_deg_s")
    return {
        key: [float(v) if np.isfinite(v) else None for v in np.rad2deg(bound)]
        for key, bound in zip(keys, limits)
    }


def run_experiment(config: ExperimentConfig, progress: bool = False) -> Result:
    """Assemble ``config`` and run it for its duration."""
    return run_closed_loop(assemble(config), config.duration, progress=progress)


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
