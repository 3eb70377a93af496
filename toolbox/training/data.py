"""Training data for the FCC predictor: simulation of an arm plant under torque steps.

Each trajectory is a sequence of segments. A segment draws a random target
(one angle per joint, center +-``angle_limit_deg``) and a random hold time.

* ``excitation: open_loop`` (the paper's arm): the segment's torque is the
  gravity-compensating torque of the target plus a random offset, preceded by
  an accelerating kick towards the new target and a braking kick against it
  (random magnitudes and durations). All torques are piecewise constant and
  fixed before the simulation starts.
* ``excitation: feedback`` (open-loop unstable arms): every sample the torque is
  the holding torque at the current angles plus a PD law towards the target
  (``M(target) (w^2 (q* - q) - 2 z w dq)``, w and z drawn per segment), plus a
  random offset per segment and white dither, clipped and rate-limited.

The network only ever sees the resulting samples ``(x, u, x_next)``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, to_dict
from toolbox.io import atomic_write
from toolbox.models import RobotArm2DOF
from toolbox.models.base import Plant
from toolbox.training.config import DataConfig
from toolbox.training.plant import ArmStatics, joint_names

logger = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
FORMAT = "ftnmpc-fcc-data"


@dataclass(frozen=True)
class Trajectories:
    """Sampled trajectories of one split.

    Attributes
    ----------
    states : ndarray, shape (n_traj, T + 1, n_x)
    inputs : ndarray, shape (n_traj, T, n_u)
        Torque held over each sample (healthy actuators, so ``p = 1``).
    dt : float
    """

    states: np.ndarray
    inputs: np.ndarray
    dt: float

    @property
    def n_samples(self) -> int:
        return self.inputs.shape[0] * self.inputs.shape[1]

    def one_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flattened one-step samples ``x (n, n_x), u (n, n_u), x_next (n, n_x)``."""
        n_x, n_u = self.states.shape[-1], self.inputs.shape[-1]
        return (
            self.states[:, :-1].reshape(-1, n_x),
            self.inputs.reshape(-1, n_u),
            self.states[:, 1:].reshape(-1, n_x),
        )


@dataclass(frozen=True)
class Dataset:
    """Train, validation and test trajectories plus the settings that made them."""

    train: Trajectories
    val: Trajectories
    test: Trajectories
    config: DataConfig

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` atomically (no pickled objects; settings as a JSON string)."""
        path = Path(path)
        arrays = {}
        for name in SPLITS:
            split = getattr(self, name)
            arrays[f"{name}_states"] = split.states
            arrays[f"{name}_inputs"] = split.inputs
        meta = {"format": FORMAT, "version": 1, "dt": self.train.dt, "config": to_dict(self.config)}
        settings = np.array(json.dumps(meta))
        atomic_write(path, lambda f: np.savez(f, settings=settings, **arrays))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a file written by :meth:`save` (``allow_pickle=False``)."""
        from toolbox.config_loader import from_dict

        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["settings"]))
                if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                    raise KeyError("format")
                splits = {
                    name: Trajectories(f[f"{name}_states"], f[f"{name}_inputs"], float(meta["dt"]))
                    for name in SPLITS
                }
        except (OSError, KeyError, ValueError) as err:
            raise ValueError(f"{path}: cannot read FCC data set ({err})") from None
        return cls(config=from_dict(DataConfig, meta["config"]), **splits)


def random_target(
    config: DataConfig, rng: np.random.Generator, previous: np.ndarray | None = None
) -> np.ndarray:
    """Random angles (rad) in center +-angle_limit_deg (and ``|q1 + q2| < link2_limit_deg``).

    With ``previous``, each angle moves by at most ``max_step_deg`` from it.
    """
    limits = np.deg2rad(np.asarray(config.angle_limit_deg))
    center = np.deg2rad(np.asarray(config.center(len(limits))))
    link2 = np.inf if config.link2_limit_deg is None else np.deg2rad(config.link2_limit_deg)
    step = np.deg2rad(config.max_step_deg)
    low, high = center - limits, center + limits
    if previous is not None:
        low, high = np.maximum(low, previous - step), np.minimum(high, previous + step)
    while True:
        target = rng.uniform(low, high)
        if abs(target[0] + target[1]) < link2:
            return target


def _inertia_and_hold(plant: Plant, statics: ArmStatics | None, q: np.ndarray):
    """M(q) (n, n) and the holding torque (n,) at one pose; the paper's arm keeps its
    closed forms (so its data set stays bit for bit what it was)."""
    if isinstance(plant, RobotArm2DOF):
        return np.asarray(ca.evalf(plant.mass_matrix(q[1]))), plant.holding_torque(*q)
    mass, hold = statics(q)
    return mass[0], hold[0]


def torque_sequence(
    config: DataConfig,
    plant: Plant,
    n_steps: int,
    rng: np.random.Generator,
    start: np.ndarray,
    statics: ArmStatics | None = None,
) -> np.ndarray:
    """Piecewise-constant open-loop torques, shape (n_steps, n_u), for one trajectory.

    ``start`` holds the initial angles (rad); the first move starts from there.
    ``statics`` (the plant's :class:`ArmStatics`) is needed for plants other than
    ``RobotArm2DOF``.
    """
    dt = plant.dt
    n_u = plant.n_u
    noise = np.asarray(config.noise_torque)
    torques = np.empty((n_steps, n_u))
    previous = np.asarray(start, float)
    tau_max = np.asarray(config.torque_limit)
    fast_max = np.asarray(config.fast_torque_limit or plant.input_limits[1], float)
    k = 0
    while k < n_steps:
        target = random_target(config, rng, previous)
        hold = max(1, round(rng.uniform(*config.hold_time) / dt))
        # draw order kept as before when fast moves are off (same data for old configs)
        fast = config.fast_fraction > 0 and rng.uniform() < config.fast_fraction
        move = rng.uniform(*(config.fast_move_time if fast else config.move_time))
        half = max(1, round(move / 2 / dt))
        # bang-bang acceleration that would cover the distance in `move` seconds
        accel = 4.0 * (target - previous) / move**2
        inertia, hold_tau = _inertia_and_hold(plant, statics, target)
        kick = rng.uniform(*config.kick_gain) * (inertia @ accel)
        pieces = [
            (half, hold_tau + kick, fast_max if fast else tau_max),
            (half, hold_tau - kick, fast_max if fast else tau_max),
            (hold, hold_tau + noise * rng.standard_normal(n_u), tau_max),
        ]
        for length, tau, bound in pieces:
            end = min(n_steps, k + length)
            torques[k:end] = np.clip(tau, -bound, bound)
            k = end
        previous = target
    rate = _rate_limit(config)
    if rate is not None:
        # closed-loop-like ramps: the NMPC moves each torque by at most `rate` per sample
        for k in range(1, n_steps):
            torques[k] = torques[k - 1] + np.clip(torques[k] - torques[k - 1], -rate, rate)
    return torques


def _rate_limit(config: DataConfig) -> np.ndarray | None:
    rate = np.asarray(config.torque_rate_limit or 0.0, float)
    return np.where(rate > 0, rate, np.inf) if np.any(rate > 0) else None


def simulate(plant: Plant, x0: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """Simulate many trajectories at once: x0 (n, n_x), torques (n, T, n_u) -> (n, T + 1, n_x)."""
    n, n_steps, n_u = torques.shape
    step = plant.step_function.map(n)
    gains = np.ones((n_u, n))
    states = np.empty((n, n_steps + 1, plant.n_x))
    states[:, 0] = x0
    x = ca.DM(x0.T)
    for k in range(n_steps):
        x = step(x, torques[:, k].T, gains)
        states[:, k + 1] = np.asarray(x).T
    return states


def feedback_run(
    config: DataConfig,
    plant: Plant,
    statics: ArmStatics,
    x0: np.ndarray,
    n_steps: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate trajectories from x0 (m, n_x) under PD + gravity compensation.

    Returns the states (m, n_steps + 1, n_x) and the applied torques (m, n_steps, n_u).
    """
    m, n, dt = len(x0), plant.n_u, plant.dt
    tau_max = np.asarray(config.torque_limit, float)
    noise = np.asarray(config.noise_torque, float)
    dither = np.asarray(config.dither_torque or np.zeros(n), float)
    rate = _rate_limit(config)
    step = plant.step_function.map(m)
    gains = np.ones((n, m))
    states = np.empty((m, n_steps + 1, plant.n_x))
    torques = np.empty((m, n_steps, n))
    states[:, 0] = x0
    target = x0[:, :n].copy()
    kp, kd = np.zeros((m, n, n)), np.zeros((m, n, n))
    offset, ends = np.zeros((m, n)), np.zeros(m, dtype=int)
    for k in range(n_steps):
        for i in np.flatnonzero(ends <= k):  # a new segment: target, gains, offset
            target[i] = random_target(config, rng, target[i])
            ends[i] = k + max(1, round(rng.uniform(*config.hold_time) / dt))
            w = rng.uniform(*config.feedback_frequency)
            z = rng.uniform(*config.feedback_damping)
            mass = statics(target[i])[0][0]
            kp[i], kd[i] = w**2 * mass, 2 * z * w * mass
            offset[i] = noise * rng.standard_normal(n)
        q, dq = states[:, k, :n], states[:, k, n:]
        u = statics(q)[1] + np.einsum("mij,mj->mi", kp, target - q)
        u += offset - np.einsum("mij,mj->mi", kd, dq) + dither * rng.standard_normal((m, n))
        u = np.clip(u, -tau_max, tau_max)
        if rate is not None and k > 0:
            u = torques[:, k - 1] + np.clip(u - torques[:, k - 1], -rate, rate)
        torques[:, k] = u
        states[:, k + 1] = np.asarray(step(states[:, k].T, u.T, gains)).T
    return states, torques


def generate_split(
    config: DataConfig,
    n_traj: int,
    seed: np.random.SeedSequence,
    plant: Plant,
    statics: ArmStatics | None = None,
) -> Trajectories:
    """``n_traj`` trajectories of ``config.duration`` s from one seed, starting at rest.

    Trajectories that leave ``reject_beyond_deg`` are redrawn from the same stream.
    ``statics`` is needed unless the plant is ``RobotArm2DOF`` driven open loop.
    """
    rng = np.random.default_rng(seed)
    n = plant.n_u
    n_steps = round(config.duration / plant.dt)
    bound = np.deg2rad(config.reject_beyond_deg)
    center = np.deg2rad(np.asarray(config.center(n)))
    states = np.empty((0, n_steps + 1, plant.n_x))
    inputs = np.empty((0, n_steps, n))
    for _attempt in range(20):
        missing = n_traj - len(states)
        x0 = np.zeros((missing, plant.n_x))
        x0[:, :n] = [random_target(config, rng) for _ in range(missing)]
        if config.excitation == "feedback":
            sim, torques = feedback_run(config, plant, statics, x0, n_steps, rng)
        else:
            torques = np.stack(
                [torque_sequence(config, plant, n_steps, rng, q0, statics) for q0 in x0[:, :n]]
            )
            sim = simulate(plant, x0, torques)
        angles = sim[..., :n] - center
        if config.link2_limit_deg is not None:
            angles = np.concatenate([angles, sim[..., :1] + sim[..., 1:2]], axis=-1)
        with np.errstate(invalid="ignore"):
            inside = np.abs(angles).max(axis=(1, 2)) <= bound
        keep = np.all(np.isfinite(sim), axis=(1, 2)) & inside
        logger.debug("kept %d of %d trajectories", keep.sum(), missing)
        states = np.concatenate([states, sim[keep]])
        inputs = np.concatenate([inputs, torques[keep]])
        if len(states) == n_traj:
            return Trajectories(states, inputs, plant.dt)
    raise RuntimeError(
        f"could not draw {n_traj} trajectories within +-{config.reject_beyond_deg} deg; "
        "lower kick_gain, angle_limit_deg or raise feedback_frequency"
    )


def _split_seeds(config: DataConfig) -> dict[str, np.random.SeedSequence]:
    return dict(zip(SPLITS, np.random.SeedSequence(config.seed).spawn(len(SPLITS))))


def _prepare(config: DataConfig, plant: Plant | None) -> tuple[Plant, ArmStatics | None]:
    """The plant (the paper's arm by default), checked against the per-joint lists."""
    if plant is None:
        plant = RobotArm2DOF(dt=0.015, n_substeps=config.n_substeps)
    try:
        config.check_joints(joint_names(plant))
    except ConfigError as err:
        raise err.within("data") from None
    legacy = isinstance(plant, RobotArm2DOF) and config.excitation == "open_loop"
    return plant, None if legacy else ArmStatics(plant)


def generate(config: DataConfig, plant: Plant | None = None) -> Dataset:
    """Train, validation and test trajectories, deterministic for ``config.seed``.

    ``plant``: healthy, states [q, dq]; the paper's arm (dt 0.015 s) by default.
    Raises ConfigError (key of ``data``) if a per-joint list does not fit it.
    """
    plant, statics = _prepare(config, plant)
    sizes = {"train": config.n_train, "val": config.n_val, "test": config.n_test}
    splits = {
        name: generate_split(config, sizes[name], seed, plant, statics)
        for name, seed in _split_seeds(config).items()
    }
    logger.info("generated %s", {k: v.n_samples for k, v in splits.items()})
    return Dataset(config=config, **splits)


def generate_test(config: DataConfig, plant: Plant | None = None) -> Trajectories:
    """Only the test split of :func:`generate` (identical to ``generate(config).test``)."""
    plant, statics = _prepare(config, plant)
    return generate_split(config, config.n_test, _split_seeds(config)["test"], plant, statics)


def coverage(traj: Trajectories, labels: tuple[str, ...] | None = None) -> dict[str, list]:
    """Min, 1st/99th percentile and max of each state (deg, deg/s) and torque (N m).

    ``labels``: the state then the input labels (default: the paper's arm's).
    """
    states = np.rad2deg(traj.states.reshape(-1, traj.states.shape[-1]))
    inputs = traj.inputs.reshape(-1, traj.inputs.shape[-1])
    labels = labels or ("th1", "th2", "dth1", "dth2", "tau1", "tau2")
    columns = [*states.T, *inputs.T]
    return {
        name: [float(v) for v in np.percentile(column, [0, 1, 99, 100])]
        for name, column in zip(labels, columns)
    }
