"""Choosing a shipped FCC network for a plant (the ``fcc`` predictor's ``model`` option)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from toolbox.config_loader import ConfigError, resolve_path
from toolbox.models.base import Plant
from toolbox.predictors.fcc import PRETRAINED, FCCPredictor


def select_pretrained(model: str, state_labels, input_labels) -> FCCPredictor:
    """The shipped network a ``model`` option names, for a plant with these labels.

    ``model`` is ``pretrained`` (the shipped network whose state and input labels
    are the plant's) or ``pretrained:NAME`` (a key of ``PRETRAINED``).

    Raises
    ------
    ConfigError
        Key ``model``: unknown name, or no shipped network for these labels.
    """
    kind, _, name = model.partition(":")
    if kind != "pretrained" or (name and name not in PRETRAINED):
        raise ConfigError(
            "model",
            f"unknown shipped network {model!r}; expected pretrained or "
            + ", ".join(f"pretrained:{n}" for n in PRETRAINED),
        )
    if name:
        return FCCPredictor.pretrained(name)
    wanted = (tuple(state_labels), tuple(input_labels))
    for candidate in PRETRAINED:
        net = FCCPredictor.pretrained(candidate)
        if (net.state_labels, net.input_labels) == wanted:
            return net
    raise ConfigError(
        "model",
        f"no shipped FCC network for a plant with states ({', '.join(wanted[0])}); "
        f"shipped: {', '.join(PRETRAINED)}; train one (docs/fcc.md) and give its file",
    )


@dataclass(frozen=True)
class FCCSettings:
    """FCC neural predictor.

    Attributes
    ----------
    model : str
        ``pretrained`` (the shipped network whose labels are the plant's),
        ``pretrained:NAME`` (``arm``, ``arm3dof``, ``ur5``) or the path of a model JSON
        file, relative to the config file's folder.
    """

    model: str = "pretrained"

    def build(self, ctx) -> FCCPredictor:
        """Predictor ``fcc``: :func:`load_fcc` for ``ctx.plant`` from ``ctx.base_dir``."""
        return load_fcc(self, ctx.plant, ctx.base_dir)


def load_fcc(settings: FCCSettings, plant: Plant, base_dir: Path | None) -> FCCPredictor:
    """The network of ``settings``, checked against the plant (ConfigError at key ``model``)."""
    if settings.model.startswith("pretrained"):
        predictor = select_pretrained(settings.model, plant.state_labels, plant.input_labels)
    else:
        path = resolve_path(settings.model, base_dir)
        if not path.is_file():
            raise ConfigError("model", f"FCC model file not found: {path}")
        try:
            predictor = FCCPredictor.load(path)
        except ValueError as err:
            raise ConfigError("model", str(err)) from None
    for kind in ("state", "input"):
        mine, theirs = getattr(predictor, f"{kind}_labels"), getattr(plant, f"{kind}_labels")
        if tuple(mine) != tuple(theirs):
            raise ConfigError(
                "model",
                f"the network's {kind}s ({', '.join(mine)}) are not the plant's "
                f"({', '.join(theirs)})",
            )
    if not math.isclose(predictor.dt, plant.dt, rel_tol=0, abs_tol=1e-12):
        raise ConfigError(
            "model", f"network was trained at dt = {predictor.dt} s but plant.dt = {plant.dt} s"
        )
    return predictor
