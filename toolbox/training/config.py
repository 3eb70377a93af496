"""Typed, frozen configuration of FCC data generation, training and validation."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from toolbox.config_loader import load_fields, load_yaml, require, to_dict
from toolbox.plant_config import PlantBlock

#: Per-joint lists of DataConfig: one entry per joint of the plant (None: the default).
PER_JOINT = (
    "angle_limit_deg",
    "angle_center_deg",
    "torque_limit",
    "noise_torque",
    "dither_torque",
    "fast_torque_limit",
    "torque_rate_limit",
)


def _pair(value: tuple[float, float], key: str, positive: bool = True) -> None:
    require(value[0] <= value[1], key, f"expected [low, high] with low <= high, got {list(value)}")
    if positive:
        require(value[0] >= 0, key, f"must be >= 0, got {list(value)}")


def _ints(value: int | tuple[int, ...]) -> tuple[int, ...]:
    return (value,) if isinstance(value, int) else tuple(value)


@dataclass(frozen=True)
class DataConfig:
    """Excitation of the plant that makes the training data (see ``docs/fcc.md``).

    Per-joint lists (``PER_JOINT``) need one entry per joint of the plant; the
    defaults are the paper's 2-DOF arm's. Keys marked (open loop) or (feedback)
    only act in that ``excitation``.

    Attributes
    ----------
    excitation : {"open_loop", "feedback"}
        ``open_loop``: torque sequences fixed before the simulation (for plants
        that are stable open loop, as the paper's arm); ``feedback``: PD plus
        gravity compensation (the plant's holding torque at the current angles)
        around random targets, plus exploration noise, so that open-loop
        unstable arms stay bounded (closed-loop-like data).
    seed : int
        Seed of the whole data set; train, validation and test draw from
        independent child streams of it.
    n_train, n_val, n_test : int
        Number of trajectories per split.
    duration : float
        Length of one trajectory in s.
    angle_limit_deg : tuple of float
        Targets of each joint angle are drawn uniformly in center +-limit, deg.
    angle_center_deg : tuple of float, optional
        Center of each joint's target range, deg (default: zeros).
    max_step_deg : float
        Largest change of each angle from one target to the next, deg.
    link2_limit_deg : float or None
        Targets keep the absolute angle of link 2, ``|q1 + q2|``, below this
        (deg): beyond 90 deg a constant torque cannot hold link 2 of the paper's
        planar arm stably. None: no such bound (spatial arms).
    hold_time : tuple of float
        Range of the time a target is held after the move, s.
    move_time : tuple of float
        Range of the duration of a move (accelerating then braking step), s.
    kick_gain : tuple of float
        Range of the random factor on the bang-bang torque of a move (0: no kick).
    torque_limit : tuple of float
        Largest absolute torque per joint, N m.
    noise_torque : tuple of float
        Standard deviation of the random offset added to the holding torque
        (held over a target's segment), N m.
    dither_torque : tuple of float, optional
        (feedback) Standard deviation of white noise added every sample, N m
        (default: none).
    feedback_frequency : tuple of float
        (feedback) Range of the natural frequency of the PD loop, drawn per
        target, rad/s.
    feedback_damping : tuple of float
        (feedback) Range of its damping ratio, drawn per target.
    reject_beyond_deg : float
        A trajectory in which an angle leaves its center by more than this (or
        ``|q1 + q2|`` exceeds it, with ``link2_limit_deg``) is discarded and
        redrawn (deg; the open-loop arm can swing over the top).
    n_substeps : int
        RK4 sub-steps of the plant per sample.
    fast_fraction : float
        (open loop) Probability that a move is a fast, closed-loop-like one (0: none): its
        duration is drawn from ``fast_move_time`` and its torques are clipped
        to ``fast_torque_limit`` instead of ``torque_limit``.
    fast_move_time : tuple of float
        Range of the duration of a fast move, s.
    fast_torque_limit : tuple of float, optional
        Largest absolute torque per joint during a fast move, N m (default: the
        plant's input limits, the NMPC's actuator bounds).
    torque_rate_limit : tuple of float, optional
        Largest torque change per sample per joint, N m (0 or None: unlimited;
        open-loop torques are then piecewise constant); the NMPC's move bound
        is 20 N m.
    """

    excitation: Literal["open_loop", "feedback"] = "open_loop"
    seed: int = 0
    n_train: int = 40
    n_val: int = 8
    n_test: int = 8
    duration: float = 20.0
    angle_limit_deg: tuple[float, ...] = (60.0, 60.0)
    angle_center_deg: tuple[float, ...] | None = None
    max_step_deg: float = 80.0
    link2_limit_deg: float | None = 75.0
    hold_time: tuple[float, float] = (0.2, 1.5)
    move_time: tuple[float, float] = (0.3, 1.0)
    kick_gain: tuple[float, float] = (0.5, 1.3)
    torque_limit: tuple[float, ...] = (80.0, 30.0)
    noise_torque: tuple[float, ...] = (4.0, 1.5)
    dither_torque: tuple[float, ...] | None = None
    feedback_frequency: tuple[float, float] = (3.0, 8.0)
    feedback_damping: tuple[float, float] = (0.5, 1.0)
    reject_beyond_deg: float = 100.0
    n_substeps: int = 20
    fast_fraction: float = 0.0
    fast_move_time: tuple[float, float] = (0.15, 0.35)
    fast_torque_limit: tuple[float, ...] | None = None
    torque_rate_limit: tuple[float, ...] | None = None

    def __post_init__(self):
        require(0 <= self.fast_fraction <= 1, "fast_fraction", "must be in [0, 1]")
        _pair(self.fast_move_time, "fast_move_time")
        require(self.fast_move_time[0] > 0, "fast_move_time", "low must be > 0 s")
        require(
            all(t > 0 for t in self.fast_torque_limit or ()), "fast_torque_limit", "must be > 0"
        )
        require(
            all(t >= 0 for t in self.torque_rate_limit or ()), "torque_rate_limit", "must be >= 0"
        )
        for name in ("n_train", "n_val", "n_test"):
            require(getattr(self, name) >= 1, name, f"must be >= 1, got {getattr(self, name)}")
        require(self.duration > 0, "duration", f"must be > 0 s, got {self.duration}")
        require(
            all(0 < a <= 180 for a in self.angle_limit_deg),
            "angle_limit_deg",
            f"must be in (0, 180] deg, got {list(self.angle_limit_deg)}",
        )
        require(self.max_step_deg > 0, "max_step_deg", "must be > 0 deg")
        require(
            self.link2_limit_deg is None or 0 < self.link2_limit_deg < 90,
            "link2_limit_deg",
            "must be in (0, 90) deg or null",
        )
        _pair(self.hold_time, "hold_time")
        require(self.hold_time[0] > 0, "hold_time", "low must be > 0 s")
        _pair(self.move_time, "move_time")
        require(self.move_time[0] > 0, "move_time", "low must be > 0 s")
        _pair(self.kick_gain, "kick_gain")
        require(all(t > 0 for t in self.torque_limit), "torque_limit", "must be > 0")
        require(all(t >= 0 for t in self.noise_torque), "noise_torque", "must be >= 0")
        require(all(t >= 0 for t in self.dither_torque or ()), "dither_torque", "must be >= 0")
        _pair(self.feedback_frequency, "feedback_frequency")
        require(self.feedback_frequency[0] > 0, "feedback_frequency", "low must be > 0 rad/s")
        _pair(self.feedback_damping, "feedback_damping")
        require(
            self.reject_beyond_deg > max(self.angle_limit_deg),
            "reject_beyond_deg",
            "must exceed the target limits angle_limit_deg",
        )
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")

    def check_joints(self, joints: tuple[str, ...]) -> None:
        """ConfigError naming the key if a per-joint list does not have one entry per joint."""
        for name in PER_JOINT:
            value = getattr(self, name)
            require(
                value is None or len(value) == len(joints),
                name,
                f"needs {len(joints)} entries, one per joint ({', '.join(joints)}), "
                f"got {len(value or ())}",
            )
        require(
            self.link2_limit_deg is None or len(joints) >= 2,
            "link2_limit_deg",
            "needs a plant with at least two joints (null disables it)",
        )

    def center(self, n: int) -> tuple[float, ...]:
        """Center of the target ranges, deg, (n,)."""
        return self.angle_center_deg or (0.0,) * n


@dataclass(frozen=True)
class NetworkConfig:
    """FCC topology and input/output form.

    Attributes
    ----------
    n_hidden : int
        Hidden tanh neurons in the cascade.
    output_activation : {"linear", "tanh"}
        Activation of the output neurons.
    output_form : {"trapezoid", "increment", "state"}
        The network predicts ``x_next - x`` (increment), ``x_next`` (state), or the
        rate increments plus the angles' deviation from trapezoidal integration of
        the rates (trapezoid; see ``docs/fcc.md``).
    """

    n_hidden: int = 12
    output_activation: Literal["linear", "tanh"] = "linear"
    output_form: Literal["trapezoid", "increment", "state"] = "trapezoid"

    def __post_init__(self):
        require(self.n_hidden >= 0, "n_hidden", f"must be >= 0, got {self.n_hidden}")


@dataclass(frozen=True)
class OptimConfig:
    """Training: full-batch LBFGS, one-step loss, optional rollout fine-tuning.

    Attributes
    ----------
    seed : int
        Seed of the weight initialization.
    max_epochs : int
        Outer LBFGS steps of the one-step phase (each ``lbfgs_iters`` iterations).
    lbfgs_iters : int
        LBFGS iterations per epoch.
    history_size : int
        LBFGS memory.
    patience : int
        Stop when the validation loss has not improved for this many epochs.
    rollout_steps : int or tuple of int
        Horizon of the multi-step (free-run) fine-tuning loss; 0 disables
        fine-tuning. A list is a curriculum: one fine-tuning stage per entry,
        in order (e.g. ``[15, 67]``: 15 steps, then 1 s).
    rollout_epochs : int or tuple of int
        Outer LBFGS steps of each fine-tuning stage (one value for all stages,
        or one per stage).
    rollout_stride : int or tuple of int
        Samples between the starts of consecutive rollout windows (one value
        for all stages, or one per stage).
    """

    seed: int = 0
    max_epochs: int = 100
    lbfgs_iters: int = 20
    history_size: int = 50
    patience: int = 15
    rollout_steps: int | tuple[int, ...] = 15
    rollout_epochs: int | tuple[int, ...] = 30
    rollout_stride: int | tuple[int, ...] = 6

    def __post_init__(self):
        require(self.max_epochs >= 1, "max_epochs", f"must be >= 1, got {self.max_epochs}")
        require(self.lbfgs_iters >= 1, "lbfgs_iters", f"must be >= 1, got {self.lbfgs_iters}")
        require(self.history_size >= 1, "history_size", f"must be >= 1, got {self.history_size}")
        require(self.patience >= 1, "patience", f"must be >= 1, got {self.patience}")
        require(
            all(s >= 0 for s in _ints(self.rollout_steps)),
            "rollout_steps",
            "must be >= 0 (0 disables)",
        )
        require(all(e >= 0 for e in _ints(self.rollout_epochs)), "rollout_epochs", "must be >= 0")
        require(all(s >= 1 for s in _ints(self.rollout_stride)), "rollout_stride", "must be >= 1")
        n = len(_ints(self.rollout_steps))
        require(n >= 1, "rollout_steps", "needs at least one entry")
        for name in ("rollout_epochs", "rollout_stride"):
            k = len(_ints(getattr(self, name)))
            require(k in (1, n), name, f"needs 1 or {n} entries (one per rollout stage), got {k}")

    def rollout_stages(self) -> list[tuple[int, int, int]]:
        """Fine-tuning stages ``(steps, epochs, stride)`` in order; stages with 0 steps
        or 0 epochs are dropped."""
        steps = _ints(self.rollout_steps)
        epochs, stride = (
            _ints(v) * (len(steps) if len(_ints(v)) == 1 else 1)
            for v in (self.rollout_epochs, self.rollout_stride)
        )
        return [(h, e, s) for h, e, s in zip(steps, epochs, stride) if h > 0 and e > 0]


@dataclass(frozen=True)
class ValidationConfig:
    """Free-run accuracy measures.

    Attributes
    ----------
    horizon : int
        Steps of the short free run (the NMPC's prediction horizon).
    long_horizon : float
        Length of the long free run, s.
    stride : int
        Samples between the starts of consecutive free runs.
    figure_duration : float
        Length of the free run shown in the figures, s.
    """

    horizon: int = 15
    long_horizon: float = 1.0
    stride: int = 5
    figure_duration: float = 10.0

    def __post_init__(self):
        require(self.horizon >= 1, "horizon", f"must be >= 1, got {self.horizon}")
        require(self.long_horizon > 0, "long_horizon", f"must be > 0 s, got {self.long_horizon}")
        require(self.stride >= 1, "stride", f"must be >= 1, got {self.stride}")
        require(self.figure_duration > 0, "figure_duration", "must be > 0 s")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that reproduces one trained FCC model.

    Attributes
    ----------
    plant : PlantBlock
        The plant that makes the data (the paper's arm by default): an
        experiment's ``plant`` block without the run's keys (``n_substeps``,
        ``initial_state``, ``measurement``; the sub-steps are ``data.n_substeps``).
    data : DataConfig
    network : NetworkConfig
    training : OptimConfig
    validation : ValidationConfig
    base_dir : str or None
        Folder of the config file (relative file names resolve against it);
        not a config key, not compared.
    """

    plant: PlantBlock = field(default_factory=PlantBlock)
    data: DataConfig = field(default_factory=DataConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    training: OptimConfig = field(default_factory=OptimConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    base_dir: str | None = field(default=None, compare=False, metadata={"config": False})

    @classmethod
    def from_dict(cls, data, base_dir: str | None = None) -> TrainConfig:
        """Build from plain data, rejecting unknown keys (errors name the key path)."""
        if isinstance(data, TrainConfig):
            return data
        return load_fields(cls, data, "", base_dir=base_dir)

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        """Read a YAML file; errors name the file or the key path."""
        return cls.from_dict(load_yaml(path), base_dir=str(Path(path).resolve().parent))

    def to_dict(self) -> dict:
        """Plain data; ``TrainConfig.from_dict(c.to_dict()) == c``."""
        return to_dict(self)
