"""Registry entries of the built-in predictors, optimizers and wrappers.

Each :class:`~toolbox.registry.Entry` here is named by an entry point in
setup.cfg and loaded on its first lookup; the plant, fault, reference and
analytic-predictor entries sit next to their implementations, the NMPC and
LQR controllers' in :mod:`toolbox.experiment`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from toolbox.config_loader import ConfigError, resolve_path
from toolbox.controllers.adaptive import Adaptive, AdaptiveSettings
from toolbox.controllers.optimizers import (
    Bobyqa,
    BobyqaSettings,
    Fatrop,
    FatropSettings,
    Ipopt,
    IpoptSettings,
    Rti,
    RtiSettings,
    Sqp,
    SqpSettings,
)
from toolbox.controllers.robust import Robust, RobustSettings
from toolbox.models.base import Plant
from toolbox.predictors.fcc import FCCPredictor
from toolbox.predictors.pretrained import select_pretrained
from toolbox.registry import Entry


@dataclass(frozen=True)
class FCCSettings:
    """FCC neural predictor.

    Attributes
    ----------
    model : str
        ``pretrained`` (the shipped network whose labels are the plant's),
        ``pretrained:NAME`` (``arm``, ``arm3dof``) or the path of a model JSON
        file, relative to the config file's folder.
    """

    model: str = "pretrained"


def build_fcc(settings: FCCSettings, plant: Plant, base_dir: Path | None) -> FCCPredictor:
    """Predictor factory: load the network and check it against the plant (key ``model``)."""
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


FCC = Entry(build_fcc, FCCSettings)
BOBYQA = Entry(Bobyqa, BobyqaSettings)
IPOPT = Entry(Ipopt, IpoptSettings)
SQP = Entry(Sqp, SqpSettings)
RTI = Entry(Rti, RtiSettings)
FATROP = Entry(Fatrop, FatropSettings)
ROBUST = Entry(Robust.from_settings, RobustSettings)
ADAPTIVE = Entry(Adaptive.from_settings, AdaptiveSettings)
