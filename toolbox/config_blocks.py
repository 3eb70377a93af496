"""Registry-resolved parts of the config: tagged fields, name lookups, options blocks.

A tagged field (``faults[i]``, ``reference``, ``controller.wrappers[i]``,
``controller.estimator``) is a mapping whose ``type`` names a registered
component; the options blocks of ``controller`` are keyed by registered
predictor, optimizer and controller names.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from toolbox import registry
from toolbox.config_loader import (
    ConfigError,
    config_fields,
    convert,
    load_fields,
    require,
)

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


def plant_params(plant_type: str, params: Any) -> Any:
    """``params`` checked against plant ``plant_type``'s settings (its defaults if None)."""
    settings = lookup("plants", plant_type, "type")
    if params is None:
        params = settings()
    require(
        isinstance(params, settings),
        "params",
        f"plant {plant_type!r} takes {settings.__name__}, got {type(params).__name__}",
    )
    return params


def load_plant_block(cls: type, data: Any, path: str) -> Any:
    """A plant block: ``type``, the plant's settings, ``cls``'s other fields.

    The settings are given either as ``params: {...}`` or flat beside ``type``
    (``{type: urdf, urdf: arm.urdf}``): a key that is not a field of ``cls`` but is
    one of the plant's settings goes to them. Both forms at once is an error.
    """
    if not isinstance(data, dict):
        return load_fields(cls, data, path)
    own = config_fields(cls)
    plant_type = data.get("type", "robot_arm")
    settings = lookup("plants", plant_type, _join(path, "type"))
    setting_keys = set(config_fields(settings)) if dataclasses.is_dataclass(settings) else set()
    flat = {k: v for k, v in data.items() if k not in own and k in setting_keys}
    if flat and "params" in data:
        raise ConfigError(
            _join(path, next(iter(flat))),
            f"plant {plant_type!r} settings given both flat and under params; use one",
        )
    if flat:
        params = convert(settings, flat, path)
    elif "params" in data:
        params = convert(settings, data["params"], _join(path, "params"))
    else:
        return load_fields(cls, data, path)
    rest = {k: v for k, v in data.items() if k != "params" and k not in flat}
    return load_fields(cls, rest, path, params=params)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key
