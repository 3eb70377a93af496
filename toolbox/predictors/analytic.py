"""Predictor from a plant's own equations, discretized with RK4 sub-steps."""

from __future__ import annotations

from dataclasses import dataclass

from toolbox.config_loader import require
from toolbox.models.base import Plant, rk4
from toolbox.predictors.base import Predictor


@dataclass(frozen=True)
class AnalyticSettings:
    """Analytic predictor: the plant's equations with RK4.

    Attributes
    ----------
    n_substeps : int
        RK4 sub-steps per sample.
    """

    n_substeps: int = 3

    def __post_init__(self):
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")

    def build(self, ctx) -> AnalyticPredictor:
        """Predictor ``analytic``: ``ctx.plant``'s equations."""
        return AnalyticPredictor(ctx.plant, n_substeps=self.n_substeps)


class AnalyticPredictor(Predictor):
    """The plant's CasADi right-hand side integrated over one sample.

    Parameters
    ----------
    plant : Plant
        Source of the equations and labels (its faults are ignored).
    dt : float, optional
        Sampling period in s; the plant's by default.
    n_substeps : int
        RK4 sub-steps per sample (3 is accurate to about 1e-6 rad per sample).
    """

    def __init__(self, plant: Plant, dt: float | None = None, n_substeps: int = 3):
        if int(n_substeps) < 1:
            raise ValueError(f"n_substeps must be >= 1, got {n_substeps!r}")
        self.plant = plant
        self.n_substeps = int(n_substeps)
        self.state_labels = plant.state_labels
        self.input_labels = plant.input_labels
        super().__init__(plant.dt if dt is None else dt)

    def expression(self, x, u, p):
        return rk4(self.plant.rhs_symbolic, x, p * u, self.dt, self.n_substeps)

    def __repr__(self) -> str:
        plant = type(self.plant).__name__
        return f"AnalyticPredictor({plant}, dt={self.dt}, n_substeps={self.n_substeps})"
