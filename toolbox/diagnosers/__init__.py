"""Fault diagnosers: detection, isolation and identification (registered role ``diagnosers``)."""

from toolbox.diagnosers.base import DIAGNOSER, Diagnoser, Diagnosis, build_diagnoser
from toolbox.diagnosers.momentum import Momentum, MomentumSettings, cusum_threshold

__all__ = [
    "DIAGNOSER",
    "Diagnoser",
    "Diagnosis",
    "Momentum",
    "MomentumSettings",
    "build_diagnoser",
    "cusum_threshold",
]
