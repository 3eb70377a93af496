"""Predictors: discrete-time models ``x_next = f(x, u, p)`` for the NMPC."""

from toolbox.predictors.analytic import AnalyticPredictor
from toolbox.predictors.base import Predictor
from toolbox.predictors.fcc import FCCPredictor

__all__ = ["AnalyticPredictor", "FCCPredictor", "Predictor"]
