"""State estimators: the full state from the sensor readings (registered role ``estimators``)."""

from toolbox.estimators.base import Estimator

__all__ = ["Estimator"]
