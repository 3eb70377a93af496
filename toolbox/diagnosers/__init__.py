"""Fault diagnosers: detection, isolation and identification (registered role ``diagnosers``)."""

from toolbox.diagnosers.base import DIAGNOSER, Diagnoser, Diagnosis, build_diagnoser
from toolbox.diagnosers.cusum import chi2_threshold, cusum_threshold
from toolbox.diagnosers.ekf import EkfGains, EkfGainsSettings
from toolbox.diagnosers.lock import LockDiagnoser, LockSettings
from toolbox.diagnosers.momentum import Momentum, MomentumSettings
from toolbox.diagnosers.search import GainSearch, SearchSettings
from toolbox.diagnosers.sensor import Sensor, SensorMomentumSettings, SensorSettings

__all__ = [
    "DIAGNOSER",
    "Diagnoser",
    "Diagnosis",
    "EkfGains",
    "EkfGainsSettings",
    "GainSearch",
    "LockDiagnoser",
    "LockSettings",
    "Momentum",
    "MomentumSettings",
    "SearchSettings",
    "Sensor",
    "SensorMomentumSettings",
    "SensorSettings",
    "build_diagnoser",
    "chi2_threshold",
    "cusum_threshold",
]
