"""Registry-resolved parts of the config: tagged fields, name lookups, options blocks.

A tagged field (``faults[i]``, ``reference``, ``controller.wrappers[i]``,
``controller.estimator``) is a mapping whose ``type`` names a registered
component; the options blocks of ``controller`` are keyed by registered
predictor, optimizer and controller names.
"""

from __future__ import annotations

from typing import Any

from toolbox import registry
from toolbox.config_loader import ConfigError, Tagged, convert, load_fields, require

#: Roles whose names key an options block of the controller config.
BLOCK_ROLES = ("controllers", "predictors", "optimizers")


def _tagged(role: str, default: str | None = None) -> Tagged:
    """A field whose ``type`` key names an entry of ``role`` (``default`` when absent)."""
    return Tagged(
        resolve=lambda name: registry.get(role, name).settings,
        name_of=lambda cls: registry.name_of(role, cls),
        default=default,
    )


FAULT = _tagged("faults", default="loss")
REFERENCE = _tagged("references", default="steps")
WRAPPER = _tagged("wrappers")
ESTIMATOR = _tagged("estimators")


def lookup(role: str, name: Any, key: str) -> registry.Entry:
    """The registry entry of ``name``; ConfigError at ``key`` if it is unknown or not a string."""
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
    settings = lookup("plants", plant_type, "type").settings
    if params is None:
        params = settings()
    require(
        isinstance(params, settings),
        "params",
        f"plant {plant_type!r} takes {settings.__name__}, got {type(params).__name__}",
    )
    return params


def load_plant_block(cls: type, data: Any, path: str) -> Any:
    """A plant block: ``type``, ``params`` as that plant's settings, ``cls``'s other fields."""
    if not isinstance(data, dict) or "params" not in data:
        return load_fields(cls, data, path)
    key = f"{path}.type" if path else "type"
    settings = lookup("plants", data.get("type", "robot_arm"), key).settings
    params = convert(settings, data["params"], f"{path}.params" if path else "params")
    rest = {k: v for k, v in data.items() if k != "params"}
    return load_fields(cls, rest, path, params=params)
