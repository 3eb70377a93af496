"""Experiment configuration: one frozen dataclass tree, loaded strictly from YAML.

Example (``examples/configs/nominal_bobyqa.yaml``)::

    name: nominal_bobyqa
    duration: 40.0
    reference: {times: [0, 10, 20, 30], angles_deg: [[40, -30], [-20, 30], [30, -20], [-30, 40]]}
    faults: []
    controller:
      predictor: analytic     # or fcc
      optimizer: bobyqa       # or ipopt, sqp
      nmpc: {horizon: 15, control_horizon: 6}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from toolbox.config_loader import ConfigError, from_dict, load_yaml, require, to_dict
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.controllers.lqr import LQRSettings
from toolbox.controllers.nmpc import NMPCSettings
from toolbox.controllers.optimizers import BobyqaSettings, IpoptSettings, SqpSettings
from toolbox.controllers.robust import RobustSettings
from toolbox.models.faults import ActuatorFault
from toolbox.models.robot_arm import ArmParams
from toolbox.references import StepReference


@dataclass(frozen=True)
class PlantConfig:
    """The simulated plant.

    Attributes
    ----------
    type : {"robot_arm"}
        Plant model.
    dt : float
        Sampling period, s.
    n_substeps : int
        RK4 sub-steps per sample of the plant simulation.
    params : ArmParams
        Physical parameters.
    initial_state : tuple of float
        State at t = 0 (rad, rad/s).
    """

    type: Literal["robot_arm"] = "robot_arm"
    dt: float = 0.015
    n_substeps: int = 20
    params: ArmParams = field(default_factory=ArmParams)
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        require(self.dt > 0, "dt", f"must be > 0 s, got {self.dt}")
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")
        require(
            len(self.initial_state) == 4, "initial_state", "needs 4 values (th1, th2, dth1, dth2)"
        )


@dataclass(frozen=True)
class AnalyticConfig:
    """Analytic predictor: the plant's equations with RK4.

    Attributes
    ----------
    n_substeps : int
        RK4 sub-steps per sample.
    """

    n_substeps: int = 3

    def __post_init__(self):
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")


@dataclass(frozen=True)
class FCCConfig:
    """FCC neural predictor.

    Attributes
    ----------
    model : str
        ``pretrained`` (the shipped network) or the path of a model JSON file.
    """

    model: str = "pretrained"


@dataclass(frozen=True)
class ControllerConfig:
    """The controller: predictor, optimizer, NMPC settings and their options.

    Attributes
    ----------
    type : {"nmpc", "lqr"}
        Controller kind: the NMPC, or the LQR baseline (settings under ``lqr``;
        it ignores predictor and optimizer).
    predictor : {"analytic", "fcc"}
        Prediction model; options under the key of the same name.
    optimizer : {"bobyqa", "ipopt", "sqp"}
        Optimizer; options under the key of the same name (``sqp``: Gauss-Newton
        SQP, the fast gradient-based path).
    wrappers : tuple of RobustSettings or AdaptiveSettings
        Fault-tolerant decorators, innermost first: ``[robust, adaptive]``
        builds ``Adaptive<Robust<NMPC>>``.
    """

    type: Literal["nmpc", "lqr"] = "nmpc"
    predictor: Literal["analytic", "fcc"] = "analytic"
    optimizer: Literal["bobyqa", "ipopt", "sqp"] = "bobyqa"
    nmpc: NMPCSettings = field(default_factory=NMPCSettings)
    bobyqa: BobyqaSettings = field(default_factory=BobyqaSettings)
    ipopt: IpoptSettings = field(default_factory=IpoptSettings)
    sqp: SqpSettings = field(default_factory=SqpSettings)
    analytic: AnalyticConfig = field(default_factory=AnalyticConfig)
    fcc: FCCConfig = field(default_factory=FCCConfig)
    lqr: LQRSettings = field(default_factory=LQRSettings)
    wrappers: tuple[RobustSettings | AdaptiveSettings, ...] = ()


@dataclass(frozen=True)
class ExperimentConfig:
    """One closed-loop experiment.

    Attributes
    ----------
    name : str
        Label for tables and figures.
    duration : float
        Simulated time, s.
    plant, controller, reference :
        Component configs.
    faults : tuple of ActuatorFault
        Faults the plant applies (the controller never sees them).
    chi_shift : int or None
        Interval shift of the chi metric in samples; the NMPC horizon by default.
    """

    name: str = "experiment"
    duration: float = 40.0
    plant: PlantConfig = field(default_factory=PlantConfig)
    reference: StepReference = field(default_factory=StepReference)
    faults: tuple[ActuatorFault, ...] = ()
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    chi_shift: int | None = None

    def __post_init__(self):
        require(self.duration > 0, "duration", f"must be > 0 s, got {self.duration}")
        require(
            self.reference.n_y == 2,
            "reference.initial_deg",
            f"the arm has 2 angles, got {self.reference.n_y}",
        )
        require(self.chi_shift is None or self.chi_shift >= 0, "chi_shift", "must be >= 0")

    def to_dict(self) -> dict:
        return to_dict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def replace(self, **changes) -> ExperimentConfig:
        """A copy with top-level fields changed (validated again)."""
        data = self.to_dict()
        data.update({k: to_dict(v) for k, v in changes.items()})
        return ExperimentConfig.from_dict(data)

    @classmethod
    def from_dict(cls, data) -> ExperimentConfig:
        return from_dict(cls, data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> ExperimentConfig:
        """Load and validate a YAML file; errors name the file and the key path."""
        data = load_yaml(path)
        try:
            return from_dict(cls, data)
        except ConfigError as err:
            raise ConfigError(err.path, f"{err.message} (in {path})") from None
