"""Command-line subcommands ``train`` and ``validate`` for the FCC predictor.

The main CLI (``toolbox.cli``) calls :func:`add_subcommands` on its subparsers.
Each subcommand's ``func(args)`` returns an exit code: 0 on success, 2 on bad
input (missing file, bad config or model) after printing one error line.
Torch is imported only by ``train``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

MODEL_FILE = "fcc_model.json"
ONE_STEP_MODEL_FILE = "fcc_model_one_step.json"


def add_subcommands(subparsers) -> None:
    """Register ``train`` and ``validate`` on an ``argparse`` subparsers object."""
    from toolbox.cli import add_quiet_option

    train = subparsers.add_parser(
        "train",
        help="generate data, train the FCC predictor, validate it",
        description="Generate open-loop data, train the FCC network, write the model JSON, "
        "validation figures and validation.json into DIR.",
    )
    train.add_argument("config", help="training config YAML (see examples/configs/train_fcc.yaml)")
    train.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_quiet_option(train, "--quiet")
    train.set_defaults(func=run_train)

    validate = subparsers.add_parser(
        "validate",
        help="free-run validation of an FCC model against the plant",
        description="Compare the free run of an FCC model with the plant on held-out test "
        "trajectories; write figures and validation.json.",
    )
    validate.add_argument(
        "model",
        help="model JSON file, or a shipped one: 'pretrained' (the paper's arm) or "
        "'pretrained:arm3dof', 'pretrained:ur5'",
    )
    validate.add_argument(
        "--out",
        default="fcc_validation",
        metavar="DIR",
        help="output directory (default: %(default)s)",
    )
    validate.add_argument(
        "--config",
        default=None,
        help="training config YAML whose plant and data sections define the test set "
        "(default: the one stored in the model file; its relative file names are taken "
        "from the working folder of the training run)",
    )
    validate.add_argument(
        "--closed-loop",
        action="store_true",
        help="also measure the errors on closed-loop trajectories (analytic NMPC on the "
        "paper profile, 20 s, without and with the fault; about 15 s extra)",
    )
    validate.set_defaults(func=run_validate)


def _error(message: str) -> int:
    print(f"toolbox: {message}", file=sys.stderr)
    return 2


def _summary(report: dict) -> str:
    parts = []
    for name, m in report["angles"].items():
        parts.append(
            f"{name}: 1-step RMSE {m['one_step_rmse_deg']:.4f}, "
            f"{report['free_run_steps']}-step RMSE {m['free_run_rmse_deg']:.4f} "
            f"max {m['free_run_max_deg']:.4f}, "
            f"{report['long_free_run_s']:g} s max {m['long_free_run_max_deg']:.4f} deg"
        )
    return "; ".join(parts)


def _history_summary(history: dict) -> dict:
    def one(v):
        out = {"best_epoch": v["best_epoch"], "epochs": len(v["val_loss"])}
        if "steps" in v:
            out["steps"] = v["steps"]
        return out

    summary = {"one_step": one(history["one_step"])}
    if "rollout" in history:
        summary["rollout"] = [one(v) for v in history["rollout"]]
    return summary


def run_train(args: argparse.Namespace) -> int:
    """``train CONFIG --out DIR``."""
    from toolbox.cli import progress_shown
    from toolbox.config_loader import ConfigError
    from toolbox.training.config import TrainConfig

    try:
        config = TrainConfig.load(args.config)
    except ConfigError as err:
        return _error(f"{args.config}: {err}" if err.path else str(err))
    try:
        from toolbox.training.train import train
    except ImportError as err:
        hint = 'the CPU build: pip install "torch==2.13.0" -e ".[train]"'
        return _error(f"training needs PyTorch ({hint}): {err}")
    from toolbox.training.validate import evaluate, validate

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return _error(f"cannot create output directory {out}: {err.strerror}")
    try:
        result = train(config, progress=progress_shown(args.quiet))
    except ConfigError as err:
        return _error(f"{args.config}: {err}")
    result.predictor.save(out / MODEL_FILE)
    result.one_step_predictor.save(out / ONE_STEP_MODEL_FILE)
    result.dataset.save(out / "data.npz")
    test = result.dataset.test
    extra = {
        "model": MODEL_FILE,
        "phase": result.predictor.metadata.get("phase"),
        "training_wall_time_s": round(result.wall_time, 2),
        "one_step_model": {
            "model": ONE_STEP_MODEL_FILE,
            "angles": evaluate(result.one_step_predictor, test, config.validation)["angles"],
        },
        "history": _history_summary(result.history),
    }
    report = validate(result.predictor, test, out, config.validation, extra=extra)
    print(f"trained in {result.wall_time:.1f} s; {_summary(report)}")
    print(f"wrote {out / MODEL_FILE}, {out / 'validation.json'}")
    return 0


def _validation_setup(args, predictor):
    """The training config and the healthy plant that make the test set."""
    from toolbox.plant_config import build_plant
    from toolbox.training.config import TrainConfig
    from toolbox.training.plant import check_arm

    if args.config is not None:
        config = TrainConfig.load(args.config)
    else:
        stored = predictor.metadata.get("config") or {}
        config = TrainConfig.from_dict(stored, base_dir=predictor.metadata.get("config_dir"))
    plant = build_plant(config.plant, base_dir=config.base_dir, n_substeps=config.data.n_substeps)
    check_arm(plant)
    return config, plant


def run_validate(args: argparse.Namespace) -> int:
    """``validate MODEL [--out DIR] [--config CONFIG]``."""
    from toolbox.config_loader import ConfigError
    from toolbox.predictors.fcc import FCCPredictor
    from toolbox.training.data import generate_test
    from toolbox.training.validate import closed_loop_trajectories, evaluate, validate

    try:
        if args.model.startswith("pretrained"):
            predictor = FCCPredictor.pretrained(args.model.partition(":")[2] or "arm")
        else:
            predictor = FCCPredictor.load(args.model)
    except ValueError as err:
        return _error(str(err))
    try:
        config, plant = _validation_setup(args, predictor)
        test = generate_test(config.data, plant)
    except ConfigError as err:
        where = args.config or f"{args.model} (stored config)"
        return _error(f"{where}: {err}")
    out = Path(args.out)
    extra = {"model": args.model}
    if getattr(args, "closed_loop", False):
        if config.plant.type != "robot_arm":
            return _error("--closed-loop replays the paper's runs: only for the robot_arm plant")
        report = evaluate(predictor, closed_loop_trajectories(), config.validation)
        extra["closed_loop"] = {
            "trajectories": "analytic NMPC (IPOPT, tuned), paper profile 20 s, no fault / "
            "50 % tau1 fault at 8 s; effective torques",
            **{k: report[k] for k in ("free_run_steps", "long_free_run_s", "stride")},
            "angles": report["angles"],
        }
    try:
        report = validate(predictor, test, out, config.validation, extra=extra)
    except OSError as err:
        return _error(f"cannot write to {out}: {err.strerror}")
    print(_summary(report))
    if "closed_loop" in report:
        print(f"closed loop: {_summary(report['closed_loop'])}")
    print(f"wrote {out / 'validation.json'}")
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m toolbox.training.cli``), for development."""
    parser = argparse.ArgumentParser(prog="toolbox-fcc")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["add_subcommands", "run_train", "run_validate"]
