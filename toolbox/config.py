"""Experiment configuration: one frozen dataclass tree, loaded strictly from YAML.

Every ``type:`` name (and ``controller.predictor`` / ``optimizer``) resolves
through :mod:`toolbox.registry`, and each component's block is validated
against its registered settings dataclass. Example
(``examples/configs/nominal_bobyqa.yaml``)::

    name: nominal_bobyqa
    duration: 40.0
    plugins: []               # modules (or .py files) that register components
    plant: {type: robot_arm, dt: 0.015, params: {m1: 5.0}}
    reference: {times: [0, 10, 20, 30], angles_deg: [[40, -30], [-20, 30], [30, -20], [-30, 40]]}
    faults: [{actuator: 0, gain: 0.5, start_time: 8.0}]    # type: loss by default
    controller:
      type: nmpc              # or lqr
      predictor: analytic     # or fcc
      optimizer: bobyqa       # or ipopt, sqp
      nmpc: {horizon: 15, control_horizon: 6}
      bobyqa: {max_evals: 2000}    # options block of a registered name
      wrappers: [{type: robust}]
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from toolbox import registry
from toolbox.config_blocks import (
    BLOCK_ROLES,
    ESTIMATOR,
    FAULT,
    REFERENCE,
    WRAPPER,
    block_names,
    block_role,
    is_default,
    lookup,
)
from toolbox.config_loader import (
    OMIT_DEFAULT,
    RELATIVE_TO,
    ConfigError,
    config_fields,
    config_yaml,
    convert,
    load_fields,
    load_yaml,
    require,
    to_dict,
)
from toolbox.diagnosers.base import DIAGNOSER
from toolbox.metrics import MetricsSettings
from toolbox.plant_config import PlantConfig
from toolbox.references import StepReference

_TYPE = type

#: Most samples of one run (46 h at 15 ms): a run's arrays are held in memory.
MAX_SAMPLES = 10_000_000


@dataclass(frozen=True, init=False)
class ControllerConfig:
    """The controller: its type, predictor, optimizer, their options and the wrappers.

    Options blocks are keyed by a registered controller, predictor or optimizer
    name (``nmpc``, ``lqr``, ``analytic``, ``fcc``, ``bobyqa``, ``ipopt``,
    ``sqp``, plugins' names) and read as attributes (``config.nmpc``); a block
    not given is its entry's default settings. Build it as
    ``ControllerConfig(predictor="fcc", optimizer="sqp", nmpc=NMPCSettings(horizon=10))``.

    Attributes
    ----------
    type : str
        Registered controller (``nmpc``; ``lqr``, the baseline, ignores
        predictor and optimizer).
    predictor, optimizer : str
        Registered names (the NMPC's prediction model and optimizer).
    wrappers : tuple of wrapper settings
        Fault-tolerant decorators, innermost first: ``[robust, adaptive]``
        builds ``Adaptive<Robust<NMPC>>``.
    options : tuple of (str, settings)
        The blocks that differ from their defaults, sorted by name (canonical,
        so equal configs compare equal).
    estimator : estimator settings or None
        Registered state estimator (``{type: ekf, ...}``, :mod:`toolbox.estimators`):
        the controller gets its estimate in place of the state. Required when
        ``plant.measurement.outputs`` is ``angles``; with ``nmpc.offset:
        disturbance_observer`` and none given, ``{type: ekf}`` with its defaults
        (:attr:`default_estimator`; a run's facts record it as ``build.default_estimator``).
    delay : {"none", "one_sample"}
        ``one_sample``: each computed input is applied one sample late (the
        solve runs during the sample, as on hardware); the controller is not told.
    time_budget : float or None
        Wall time per control step, s (``0.005``): every optimizer stops at it
        and applies the best plan found so far; None: no limit.
    diagnoser : diagnoser settings or None
        A diagnoser that only reports (:mod:`toolbox.diagnosers`); not with ``adaptive``.
    """

    type: str = "nmpc"
    predictor: str = "analytic"
    optimizer: str = "bobyqa"
    wrappers: tuple[Annotated[Any, WRAPPER], ...] = ()
    options: tuple[tuple[str, Any], ...] = ()
    estimator: Annotated[Any, ESTIMATOR] | None = None
    delay: Literal["none", "one_sample"] = "none"
    time_budget: float | None = None
    diagnoser: Annotated[Any, DIAGNOSER] | None = None

    def __init__(
        self,
        type: str = "nmpc",
        predictor: str = "analytic",
        optimizer: str = "bobyqa",
        wrappers=(),
        options=(),
        estimator=None,
        delay: str = "none",
        time_budget: float | None = None,
        diagnoser=None,
        **blocks,
    ):
        blocks = {**dict(options), **blocks}
        for name, value in blocks.items():
            if not is_dataclass(value) or isinstance(value, _TYPE):
                raise TypeError(f"controller block {name!r} must be a settings dataclass")
        kept = sorted((n, b) for n, b in blocks.items() if not is_default(b))
        if estimator is None and _observes_disturbances(type, blocks.get("nmpc")):
            estimator = _observer_estimator()  # the disturbance observer is an estimator
        require(
            delay in ("none", "one_sample"),
            "delay",
            f"expected one of 'none', 'one_sample', got {delay!r}",
        )
        for key, value in (
            ("type", type),
            ("predictor", predictor),
            ("optimizer", optimizer),
            ("wrappers", tuple(wrappers)),
            ("options", tuple(kept)),
            ("estimator", estimator),
            ("delay", delay),
            ("time_budget", None if time_budget is None else float(time_budget)),
            ("diagnoser", diagnoser),
        ):
            object.__setattr__(self, key, value)
        require(
            time_budget is None or time_budget > 0,
            "time_budget",
            f"must be > 0 s, got {time_budget}",
        )

    @property
    def default_estimator(self) -> bool:
        """Whether the estimator is the one ``nmpc.offset: disturbance_observer`` gets
        when none is given: the EKF with its defaults. A config that writes
        ``estimator: {type: ekf}`` out is the same config (equal, the same run id), so
        this reads the estimator, not how the file spelled it."""
        return (
            _observes_disturbances(self.type, self.block("nmpc"))
            and self.estimator == _observer_estimator()
        )

    def block(self, name: str) -> Any:
        """Settings of the options block ``name``; ConfigError if no such name is registered."""
        for key, value in self.options:
            if key == name:
                return value
        role = block_role(name)
        if role is None:
            raise ConfigError(name, f"no options block; registered: {', '.join(block_names())}")
        return registry.get(role, name)()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in self.__dataclass_fields__:
            raise AttributeError(name)
        try:
            return self.block(name)
        except ConfigError as err:
            raise AttributeError(f"ControllerConfig has no {err}") from None

    @classmethod
    def __config_load__(cls, data: Any, path: str) -> ControllerConfig:
        if not isinstance(data, dict):
            raise ConfigError(path, "expected a mapping for ControllerConfig")
        join = lambda key: f"{path}.{key}" if path else key  # noqa: E731
        names = {}
        for key, role in zip(("type", "predictor", "optimizer"), BLOCK_ROLES):
            names[key] = data.get(key, cls.__dataclass_fields__[key].default)
            lookup(role, names[key], join(key))
        hints = typing.get_type_hints(cls, include_extras=True)
        wrappers = convert(hints["wrappers"], data.get("wrappers", []), join("wrappers"))
        loop = {k: convert(hints[k], data[k], join(k)) for k in _LOOP_KEYS if k in data}
        blocks = {}
        for key, value in data.items():
            if key in ("type", "predictor", "optimizer", "wrappers", *_LOOP_KEYS):
                continue
            role = block_role(key)
            if role is None:
                raise ConfigError(
                    join(str(key)),
                    "unknown key; expected one of optimizer, predictor, type, wrappers, diagnoser, "
                    "estimator, delay, time_budget or an options block of a registered name: "
                    f"{', '.join(block_names())}",
                )
            blocks[key] = convert(registry.get(role, key), value, join(key))
        try:
            return cls(**names, wrappers=wrappers, **loop, **blocks)
        except ConfigError as err:
            raise err.within(path) from None

    def __config_dump__(self) -> dict:
        data: dict[str, Any] = {
            "type": self.type,
            "predictor": self.predictor,
            "optimizer": self.optimizer,
        }
        for name in dict.fromkeys([self.type, self.predictor, self.optimizer, *dict(self.options)]):
            data[name] = to_dict(self.block(name))
        data["wrappers"] = [WRAPPER.dump(w) for w in self.wrappers]
        tagged = {"estimator": ESTIMATOR, "diagnoser": DIAGNOSER}  # when set: older dumps same
        data |= {k: t.dump(v) for k, t in tagged.items() if (v := getattr(self, k)) is not None}
        if self.delay != "none":
            data["delay"] = self.delay
        if self.time_budget is not None:
            data["time_budget"] = self.time_budget
        return data


@dataclass(frozen=True)
class ExperimentConfig:
    """One closed-loop experiment.

    Attributes
    ----------
    name : str
        Label for tables and figures.
    duration : float
        Simulated time, s.
    plant, controller : PlantConfig, ControllerConfig
    reference : reference settings
        Registered reference (``steps``: StepReference).
    faults : tuple of fault settings
        Faults the plant applies (the controller never sees them); ``loss``
        (ActuatorFault) unless a fault names another ``type``. Sensor faults
        (``sensor_bias``, ``sensor_drift``: :class:`toolbox.measurement.SensorFault`)
        act on the readings instead.
    chi_shift : int or None
        Interval shift of the chi metric in samples; the NMPC horizon by default.
    metrics : MetricsSettings or None
        How the run is scored (``{recovery_band_deg: 1.0}``); None: the defaults
        (not written to the dumped config).
    plugins : tuple of str
        Modules (or ``.py`` files, relative to the config file) imported before
        the rest of the config is read; they register their components.
    base_dir : str or None
        Folder of the config file (relative paths resolve against it); not a
        config key, not compared.
    """

    name: str = "experiment"
    duration: float = 40.0
    plant: PlantConfig = field(default_factory=PlantConfig)
    reference: Annotated[Any, REFERENCE] = field(default_factory=StepReference)
    faults: tuple[Annotated[Any, FAULT], ...] = ()
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    chi_shift: int | None = None
    metrics: MetricsSettings | None = field(default=None, metadata={OMIT_DEFAULT: True})
    plugins: tuple[str, ...] = ()
    base_dir: str | None = field(default=None, compare=False, metadata={"config": False})

    def __post_init__(self):
        require(self.duration > 0, "duration", f"must be > 0 s, got {self.duration}")
        samples = self.duration / self.plant.dt
        require(
            samples <= MAX_SAMPLES,
            "duration",
            f"{self.duration:g} s is {samples:.3g} samples of {self.plant.dt} s; "
            f"at most {MAX_SAMPLES:,} samples",
        )
        try:  # a reference that reads a file (csv) reads it relative to the config's folder
            object.__setattr__(self, "reference", self.reference.located(self.base_dir))
        except ConfigError as err:
            raise err.within("reference") from None
        require(self.chi_shift is None or self.chi_shift >= 0, "chi_shift", "must be >= 0")
        m = self.plant.measurement
        require(
            m is None or m.outputs != "angles" or self.controller.estimator is not None,
            "controller.estimator",
            "required when plant.measurement.outputs is angles (the controller needs the "
            "full state); for example {type: ekf}",
        )

    def to_dict(self) -> dict:
        return to_dict(self)

    def to_yaml(self, keep_paths: bool = False) -> str:
        """The config as YAML; ``keep_paths``: with a ``relative_to`` line naming
        :attr:`base_dir`, so that the file's relative paths (URDF, model, plugin
        files) still resolve when it is saved in another folder (a run's
        ``config.yaml``)."""
        return config_yaml(self.to_dict(), self.base_dir if keep_paths else None)

    def replace(self, **changes) -> ExperimentConfig:
        """A copy with top-level fields changed (validated again)."""
        unknown = sorted(set(changes) - set(config_fields(ExperimentConfig)))
        if unknown:
            raise ConfigError(unknown[0], "unknown key")
        data = self.to_dict()
        data.update({k: to_dict(v) for k, v in changes.items()})
        return ExperimentConfig.load(data, base_dir=self.base_dir)

    @classmethod
    def from_dict(cls, data) -> ExperimentConfig:
        return cls.load(data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> ExperimentConfig:
        """Load and validate a YAML file; errors name the file and the key path.

        Relative paths in it resolve against its folder, or against the folder
        its top-level ``relative_to`` key names (see :meth:`to_yaml`).
        """
        data = load_yaml(path)
        try:
            base_dir = Path(path).resolve().parent
            if isinstance(data, dict) and RELATIVE_TO in data:
                data = dict(data)
                folder = convert(str, data.pop(RELATIVE_TO), RELATIVE_TO)
                base_dir = base_dir / Path(folder).expanduser()
                require(base_dir.is_dir(), RELATIVE_TO, f"no such folder: {base_dir}")
            return cls.load(data, base_dir=str(base_dir.resolve()))
        except ConfigError as err:
            raise ConfigError(err.path, f"{err.message} (in {path})") from None

    @classmethod
    def load(cls, data: Any, path: str = "", base_dir: str | None = None) -> ExperimentConfig:
        """Import the ``plugins`` of ``data``, then build the config strictly.

        A relative ``.py`` plugin is kept as an absolute path, so that the config's
        ``to_dict`` (and a run's saved ``config.yaml``) loads from any folder.
        """
        if isinstance(data, dict) and "plugins" in data:
            key = f"{path}.plugins" if path else "plugins"
            plugins = convert(tuple[str, ...], data["plugins"], key)
            registry.load_plugins(plugins, base_dir)
            data = {**data, "plugins": [_plugin_path(p, base_dir) for p in plugins]}
        return load_fields(cls, data, path, base_dir=base_dir)

    __config_load__ = load

    def __reduce__(self):
        # rebuilt from plain data, so that a spawned process first imports the plugins
        return (_rebuild, (self.to_dict(), self.base_dir))


def _plugin_path(plugin: str, base_dir: str | None) -> str:
    """A ``.py`` plugin relative to ``base_dir`` as an absolute path; other entries as given."""
    if plugin.endswith(".py") and base_dir is not None and not Path(plugin).is_absolute():
        return str((Path(base_dir) / plugin).resolve())
    return plugin


def _rebuild(data: dict, base_dir: str | None) -> ExperimentConfig:
    return ExperimentConfig.load(data, base_dir=base_dir)


def _observes_disturbances(controller: str, nmpc: Any) -> bool:
    """Whether controller ``controller`` with NMPC settings ``nmpc`` (None: the defaults)
    estimates input disturbances (``offset: disturbance_observer``)."""
    return controller == "nmpc" and getattr(nmpc, "offset", None) == "disturbance_observer"


def _observer_estimator() -> Any:
    """The estimator of a disturbance observer when the config gives none: the EKF's defaults."""
    return registry.get("estimators", "ekf")()


#: ControllerConfig keys of the closed loop (not options blocks).
_LOOP_KEYS = ("estimator", "delay", "time_budget", "diagnoser")
