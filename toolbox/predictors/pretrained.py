"""Choosing a shipped FCC network for a plant (the ``fcc`` predictor's ``model`` option)."""

from __future__ import annotations

from toolbox.config_loader import ConfigError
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
