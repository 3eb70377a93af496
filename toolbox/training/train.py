"""Training of the FCC predictor: full-batch LBFGS on the one-step-ahead loss,
then optional LBFGS fine-tuning on a multi-step (rollout) loss.

Imports torch; nothing on the runtime path imports this module.
"""

from __future__ import annotations

import copy
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from toolbox.config_loader import to_dict
from toolbox.models.base import Plant
from toolbox.plant_config import build_plant
from toolbox.predictors.fcc import FCCPredictor
from toolbox.training.config import TrainConfig
from toolbox.training.data import Dataset, Trajectories, generate
from toolbox.training.fcc_torch import FCCNet
from toolbox.training.plant import check_arm

logger = logging.getLogger(__name__)


@dataclass
class TrainResult:
    """Outcome of :func:`train`.

    Attributes
    ----------
    predictor : FCCPredictor
        The selected model (fine-tuned if a fine-tuning stage improved its
        validation rollout loss, else the one-step model). Each stage keeps its
        best-validation weights, so a stage never makes its own loss worse.
    one_step_predictor : FCCPredictor
        The model after the one-step phase only.
    history : dict
        ``"one_step"``: per-epoch losses (lists of floats), best epoch and loss of
        the one-step phase; ``"rollout"``: a list with the same per fine-tuning
        stage (plus its ``steps``, ``stride`` and ``val_loss_before``).
    wall_time : float
        Seconds spent in training (data generation excluded).
    dataset : Dataset
    """

    predictor: FCCPredictor
    one_step_predictor: FCCPredictor
    history: dict = field(default_factory=dict)
    wall_time: float = 0.0
    dataset: Dataset | None = None


def _tensors(traj: Trajectories):
    x, u, xn = traj.one_step()
    return tuple(torch.as_tensor(a, dtype=torch.float64) for a in (x, u, xn))


def _windows(traj: Trajectories, horizon: int, stride: int):
    """Rollout windows: x0 (w, n_x), inputs (w, H, n_u), states (w, H, n_x)."""
    starts = np.arange(0, traj.inputs.shape[1] - horizon + 1, stride)
    idx = starts[:, None] + np.arange(horizon)[None, :]
    x0 = traj.states[:, starts].reshape(-1, traj.states.shape[-1])
    u = traj.inputs[:, idx].reshape(-1, horizon, traj.inputs.shape[-1])
    xs = traj.states[:, idx + 1].reshape(-1, horizon, traj.states.shape[-1])
    return tuple(torch.as_tensor(a, dtype=torch.float64) for a in (x0, u, xs))


def rollout_loss(net: FCCNet, x0, u, xs, state_scale) -> torch.Tensor:
    """Mean squared scaled state error over free runs of the network."""
    x = x0
    total = x0.new_zeros(())
    for j in range(u.shape[1]):
        x = net(x, u[:, j])
        total = total + torch.mean(((x - xs[:, j]) / state_scale) ** 2)
    return total / u.shape[1]


def _init_output_least_squares(net: FCCNet, x, u, xn) -> None:
    """Output weights by ridge least squares on the initial hidden features."""
    with torch.no_grad():
        a = net.features(x, u)
        y = net.target(x, xn)
        gram = a.T @ a + 1e-6 * torch.eye(a.shape[1], dtype=a.dtype)
        net.output.copy_(torch.linalg.solve(gram, a.T @ y).T)


def _lbfgs_phase(net, loss_fn, val_fn, epochs, iters, history_size, patience, desc, progress):
    """Run LBFGS epochs with early stopping on ``val_fn``; return (losses, val_losses, best)."""
    opt = torch.optim.LBFGS(
        net.parameters(),
        lr=1.0,
        max_iter=iters,
        history_size=history_size,
        line_search_fn="strong_wolfe",
        tolerance_grad=1e-12,
        tolerance_change=1e-15,
    )

    def closure():
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    with torch.no_grad():
        best_val = float(val_fn())
    best_state, best_epoch = copy.deepcopy(net.state_dict()), 0
    losses, val_losses = [], []
    bar = tqdm(range(1, epochs + 1), desc=desc, disable=not progress, leave=False)
    for epoch in bar:
        loss = float(opt.step(closure).detach())
        with torch.no_grad():
            val = float(val_fn())
        losses.append(loss)
        val_losses.append(val)
        if not np.isfinite(loss) or not np.isfinite(val):
            logger.warning("%s: non-finite loss at epoch %d; stopping", desc, epoch)
            break
        if val < best_val:
            best_val, best_state, best_epoch = val, copy.deepcopy(net.state_dict()), epoch
        bar.set_postfix(loss=f"{loss:.3e}", val=f"{val:.3e}", best=best_epoch)
        if epoch - best_epoch >= patience:
            break
    net.load_state_dict(best_state)
    return losses, val_losses, best_epoch, best_val


def train(
    config: TrainConfig, dataset: Dataset | None = None, progress: bool = True
) -> TrainResult:
    """Generate data (unless given), train, and return the exported predictors.

    Deterministic for ``config.data.seed`` and ``config.training.seed`` (on one
    machine and thread count). The network's inputs and outputs are sized from
    ``config.plant``. Raises ConfigError (key path) if the plant cannot be built
    or a per-joint list of ``config.data`` does not fit it.
    """
    plant = build_plant(config.plant, base_dir=config.base_dir, n_substeps=config.data.n_substeps)
    check_arm(plant)
    if dataset is None:
        dataset = generate(config.data, plant)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # deterministic, and faster than 2 for a net this small
    try:
        return _train(config, dataset, plant, progress)
    finally:
        torch.set_num_threads(threads)


def config_dir(config: TrainConfig) -> str | None:
    """The config file's folder, relative to the working folder if it lies inside it
    (stored with the model, so that ``toolbox validate`` finds the plant's files)."""
    if config.base_dir is None:
        return None
    path = Path(config.base_dir)
    inside = path.is_relative_to(Path.cwd())
    return os.path.relpath(path) if inside else str(path)


def _train(config: TrainConfig, dataset: Dataset, plant: Plant, progress: bool):
    opt = config.training
    start = time.perf_counter()
    torch.manual_seed(opt.seed)
    gen = torch.Generator().manual_seed(opt.seed)
    net = FCCNet(
        plant.n_x,
        plant.n_u,
        config.network.n_hidden,
        config.network.output_activation,
        config.network.output_form,
        generator=gen,
        dt=plant.dt,
    )
    x, u, xn = _tensors(dataset.train)
    vx, vu, vxn = _tensors(dataset.val)
    net.set_scaling(torch.cat([x, u], 1).numpy(), net.raw_target(x, xn).numpy())
    if config.network.output_activation == "linear":
        _init_output_least_squares(net, x, u, xn)
    y, vy = net.target(x, xn), net.target(vx, vxn)

    def one_step_loss():
        return torch.mean((net.scaled_output(x, u) - y) ** 2)

    def one_step_val():
        return torch.mean((net.scaled_output(vx, vu) - vy) ** 2)

    losses, val_losses, best_epoch, best_val = _lbfgs_phase(
        net,
        one_step_loss,
        one_step_val,
        opt.max_epochs,
        opt.lbfgs_iters,
        opt.history_size,
        opt.patience,
        "one-step LBFGS",
        progress,
    )
    history = {
        "one_step": {
            "train_loss": losses,
            "val_loss": val_losses,
            "best_epoch": best_epoch,
            "best_val_loss": best_val,
        }
    }
    labels = (plant.state_labels, plant.input_labels)
    meta = {"config": to_dict(config), "config_dir": config_dir(config), "phase": "one-step"}
    one_step = net.to_predictor(plant.dt, *labels, metadata=dict(meta))
    final = one_step

    stages = opt.rollout_stages()
    if stages:
        state_scale = torch.as_tensor(
            dataset.train.states.reshape(-1, plant.n_x).std(axis=0), dtype=torch.float64
        )
        history["rollout"] = []
        improved = False
        for steps, epochs, stride in stages:
            w = _windows(dataset.train, steps, stride)
            vw = _windows(dataset.val, steps, stride)
            with torch.no_grad():
                start_val = float(rollout_loss(net, *vw, state_scale))
            r_losses, r_val, r_best, r_best_val = _lbfgs_phase(
                net,
                lambda w=w: rollout_loss(net, *w, state_scale),
                lambda vw=vw: rollout_loss(net, *vw, state_scale),
                epochs,
                opt.lbfgs_iters,
                opt.history_size,
                opt.patience,
                f"{steps}-step rollout LBFGS",
                progress,
            )
            history["rollout"].append(
                {
                    "steps": steps,
                    "stride": stride,
                    "train_loss": r_losses,
                    "val_loss": r_val,
                    "best_epoch": r_best,
                    "best_val_loss": r_best_val,
                    "val_loss_before": start_val,
                }
            )
            improved = improved or r_best > 0
        if improved:
            final = net.to_predictor(plant.dt, *labels, metadata={**meta, "phase": "rollout"})
    wall = time.perf_counter() - start
    for pred in (one_step, final):
        pred.metadata["wall_time_s"] = round(wall, 2)
        pred.metadata["versions"] = {"torch": torch.__version__, "numpy": np.__version__}
    logger.info("trained in %.1f s", wall)
    return TrainResult(final, one_step, history, wall, dataset)
