"""Training data for the FCC predictor: open-loop simulation of the arm under torque steps.

Each trajectory is a sequence of segments. A segment draws a random target
(th1, th2) in +-``angle_limit_deg`` and a random hold time; its torque is the
gravity-compensating torque of the target plus a random offset, preceded by
an accelerating kick towards the new target and a braking kick against it
(random magnitudes and durations). All torques are piecewise constant and
fixed before the simulation starts (open loop). The network only ever sees
the resulting samples ``(x, u, x_next)``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.config_loader import to_dict
from toolbox.io import atomic_write
from toolbox.models import RobotArm2DOF
from toolbox.training.config import DataConfig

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
    """Random angles (rad) in +-angle_limit_deg with ``|th1 + th2| < link2_limit_deg``.

    With ``previous``, each angle moves by at most ``max_step_deg`` from it.
    """
    limits = np.deg2rad(np.asarray(config.angle_limit_deg))
    link2 = np.deg2rad(config.link2_limit_deg)
    step = np.deg2rad(config.max_step_deg)
    low, high = -limits, limits
    if previous is not None:
        low, high = np.maximum(low, previous - step), np.minimum(high, previous + step)
    while True:
        target = rng.uniform(low, high)
        if abs(target[0] + target[1]) < link2:
            return target


def torque_sequence(
    config: DataConfig,
    plant: RobotArm2DOF,
    n_steps: int,
    rng: np.random.Generator,
    start: np.ndarray,
) -> np.ndarray:
    """Piecewise-constant open-loop torques, shape (n_steps, 2), for one trajectory.

    ``start`` holds the initial angles (rad); the first move starts from there.
    """
    dt = plant.dt
    noise = np.asarray(config.noise_torque)
    torques = np.empty((n_steps, 2))
    previous = np.asarray(start, float)
    tau_max = np.asarray(config.torque_limit)
    fast_max = np.asarray(config.fast_torque_limit)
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
        inertia = np.asarray(ca.evalf(plant.mass_matrix(target[1])))
        kick = rng.uniform(*config.kick_gain) * (inertia @ accel)
        hold_tau = plant.holding_torque(*target)
        pieces = [
            (half, hold_tau + kick, fast_max if fast else tau_max),
            (half, hold_tau - kick, fast_max if fast else tau_max),
            (hold, hold_tau + noise * rng.standard_normal(2), tau_max),
        ]
        for length, tau, bound in pieces:
            end = min(n_steps, k + length)
            torques[k:end] = np.clip(tau, -bound, bound)
            k = end
        previous = target
    rate = np.asarray(config.torque_rate_limit, float)
    if np.any(rate > 0):
        # closed-loop-like ramps: the NMPC moves each torque by at most `rate` per sample
        rate = np.where(rate > 0, rate, np.inf)
        for k in range(1, n_steps):
            torques[k] = torques[k - 1] + np.clip(torques[k] - torques[k - 1], -rate, rate)
    return torques


def simulate(plant: RobotArm2DOF, x0: np.ndarray, torques: np.ndarray) -> np.ndarray:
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


def generate_split(
    config: DataConfig, n_traj: int, seed: np.random.SeedSequence, plant: RobotArm2DOF
) -> Trajectories:
    """``n_traj`` trajectories of ``config.duration`` s from one seed, starting at rest.

    Trajectories that leave ``reject_beyond_deg`` are redrawn from the same stream.
    """
    rng = np.random.default_rng(seed)
    n_steps = round(config.duration / plant.dt)
    bound = np.deg2rad(config.reject_beyond_deg)
    states = np.empty((0, n_steps + 1, plant.n_x))
    inputs = np.empty((0, n_steps, plant.n_u))
    for _attempt in range(20):
        missing = n_traj - len(states)
        x0 = np.zeros((missing, plant.n_x))
        x0[:, :2] = [random_target(config, rng) for _ in range(missing)]
        torques = np.stack(
            [torque_sequence(config, plant, n_steps, rng, start) for start in x0[:, :2]]
        )
        sim = simulate(plant, x0, torques)
        angles = np.concatenate([sim[..., :2], sim[..., :1] + sim[..., 1:2]], axis=-1)
        keep = np.all(np.isfinite(sim), axis=(1, 2)) & (np.abs(angles).max(axis=(1, 2)) <= bound)
        logger.debug("kept %d of %d trajectories", keep.sum(), missing)
        states = np.concatenate([states, sim[keep]])
        inputs = np.concatenate([inputs, torques[keep]])
        if len(states) == n_traj:
            return Trajectories(states, inputs, plant.dt)
    raise RuntimeError(
        f"could not draw {n_traj} trajectories within +-{config.reject_beyond_deg} deg; "
        "lower kick_gain or angle_limit_deg"
    )


def _split_seeds(config: DataConfig) -> dict[str, np.random.SeedSequence]:
    return dict(zip(SPLITS, np.random.SeedSequence(config.seed).spawn(len(SPLITS))))


def generate(config: DataConfig, dt: float = 0.015) -> Dataset:
    """Train, validation and test trajectories, deterministic for ``config.seed``."""
    plant = RobotArm2DOF(dt=dt, n_substeps=config.n_substeps)
    sizes = {"train": config.n_train, "val": config.n_val, "test": config.n_test}
    splits = {
        name: generate_split(config, sizes[name], seed, plant)
        for name, seed in _split_seeds(config).items()
    }
    logger.info("generated %s", {k: v.n_samples for k, v in splits.items()})
    return Dataset(config=config, **splits)


def generate_test(config: DataConfig, dt: float = 0.015) -> Trajectories:
    """Only the test split of :func:`generate` (identical to ``generate(config).test``)."""
    plant = RobotArm2DOF(dt=dt, n_substeps=config.n_substeps)
    return generate_split(config, config.n_test, _split_seeds(config)["test"], plant)


def coverage(traj: Trajectories) -> dict[str, list[float]]:
    """1st/99th percentile and extremes of each state (deg, deg/s) and torque (N m)."""
    out = {}
    states = np.rad2deg(traj.states.reshape(-1, traj.states.shape[-1]))
    inputs = traj.inputs.reshape(-1, traj.inputs.shape[-1])
    names = ("th1", "th2", "dth1", "dth2")
    for i, name in enumerate(names):
        out[name] = [float(v) for v in np.percentile(states[:, i], [0, 1, 99, 100])]
    for i, name in enumerate(("tau1", "tau2")):
        out[name] = [float(v) for v in np.percentile(inputs[:, i], [0, 1, 99, 100])]
    return out
