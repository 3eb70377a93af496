"""Fault-tolerant neural NMPC toolbox: plants, predictors, controllers, experiments."""

__version__ = "0.1.0"
