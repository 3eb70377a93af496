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
    train = subparsers.add_parser(
        "train",
        help="generate data, train the FCC predictor, validate it",
        description="Generate open-loop data, train the FCC network, write the model JSON, "
        "validation figures and validation.json into DIR.",
    )
    train.add_argument("config", help="training config YAML (see examples/configs/train_fcc.yaml)")
    train.add_argument("--out", required=True, metavar="DIR", help="output directory")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=run_train)

    validate = subparsers.add_parser(
        "validate",
        help="free-run validation of an FCC model against the plant",
        description="Compare the free run of an FCC model with the plant on held-out test "
        "trajectories; write figures and validation.json.",
    )
    validate.add_argument("model", help="model JSON file, or 'pretrained' for the shipped model")
    validate.add_argument(
        "--out",
        default="fcc_validation",
        metavar="DIR",
        help="output directory (default: %(default)s)",
    )
    validate.add_argument(
        "--config",
        default=None,
        help="training config YAML whose data section defines the test set "
        "(default: the one stored in the model file)",
    )
    validate.set_defaults(func=run_validate)


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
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
    from toolbox.config_loader import ConfigError
    from toolbox.training.config import TrainConfig

    try:
        config = TrainConfig.load(args.config)
    except ConfigError as err:
        return _error(f"{args.config}: {err}" if err.path else str(err))
    try:
        from toolbox.training.train import train
    except ImportError as err:
        return _error(f"training needs PyTorch (pip install ftnmpc[train]): {err}")
    from toolbox.training.validate import evaluate, validate

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return _error(f"cannot create output directory {out}: {err.strerror}")
    result = train(config, progress=not args.quiet)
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


def run_validate(args: argparse.Namespace) -> int:
    """``validate MODEL [--out DIR] [--config CONFIG]``."""
    from toolbox.config_loader import ConfigError
    from toolbox.predictors.fcc import FCCPredictor
    from toolbox.training.config import DataConfig, TrainConfig
    from toolbox.training.data import generate_test
    from toolbox.training.validate import validate

    try:
        if args.model == "pretrained":
            predictor = FCCPredictor.pretrained()
        else:
            predictor = FCCPredictor.load(args.model)
    except ValueError as err:
        return _error(str(err))
    try:
        if args.config is not None:
            config = TrainConfig.load(args.config)
        else:
            stored = predictor.metadata.get("config")
            config = TrainConfig.from_dict(stored) if stored else TrainConfig(data=DataConfig())
    except ConfigError as err:
        where = args.config or f"{args.model} (stored config)"
        return _error(f"{where}: {err}")
    test = generate_test(config.data, dt=predictor.dt)
    out = Path(args.out)
    try:
        report = validate(predictor, test, out, config.validation, extra={"model": args.model})
    except OSError as err:
        return _error(f"cannot write to {out}: {err.strerror}")
    print(_summary(report))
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
