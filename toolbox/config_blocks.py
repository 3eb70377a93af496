"""Registry-resolved parts of the config: tagged fields, name lookups, options blocks.

A tagged field (``faults[i]``, ``reference``, ``controller.wrappers[i]``,
``controller.estimator``) is a mapping whose ``type`` names a registered
component; the options blocks of ``controller`` are keyed by registered
predictor, optimizer and controller names.
"""

from __future__ import annotations

from typing import Any

from toolbox import registry
from toolbox.config_loader import ConfigError

#: Roles whose names key an options block of the controller config.
BLOCK_ROLES = ("controllers", "predictors", "optimizers")


FAULT = registry.tagged("faults", default="loss")
REFERENCE = registry.tagged("references", default="steps")
WRAPPER = registry.tagged("wrappers")
ESTIMATOR = registry.tagged("estimators")


def lookup(role: str, name: Any, key: str) -> type:
    """The settings class registered as ``name``; ConfigError at ``key`` if unknown or not a str."""
    if not isinstance(name, str):
        raise ConfigError(key, f"expected a string, got {type(name).__name__} {name!r}")
    try:
        return registry.get(role, name)
    except ConfigError as err:
        raise err.within(key) from None


def is_default(settings: Any) -> bool:
    """Whether ``settings`` equals its class's defaults (False if they cannot be built)."""
    try:
        return settings == type(settings)()
    except (TypeError, ValueError):
        return False


def block_role(name: str) -> str | None:
    """The role whose registered ``name`` keys an options block, or None."""
    return next((role for role in BLOCK_ROLES if name in registry.names(role)), None)


def block_names() -> list[str]:
    """Every registered name that may key an options block, sorted."""
    return sorted({n for role in BLOCK_ROLES for n in registry.names(role)})
