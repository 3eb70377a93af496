"""Typed, frozen config dataclasses from YAML: one strict loader for every component.

Each config class is a frozen dataclass whose ``__post_init__`` checks its own
values with :func:`require`. :func:`from_dict` builds it from plain data
(YAML), rejects unknown keys and wrong types, and prefixes every error with
the key path, for example ``controller.nmpc.horizon: must be >= control_horizon``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """Invalid configuration; ``str()`` starts with the key path of the bad value."""

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)

    def within(self, prefix: str) -> ConfigError:
        """The same error with ``prefix`` in front of its key path."""
        path = f"{prefix}.{self.path}" if self.path and prefix else (prefix or self.path)
        return ConfigError(path, self.message)


def require(condition: bool, key: str, message: str) -> None:
    """Raise ``ConfigError(key, message)`` unless ``condition``; for ``__post_init__`` checks."""
    if not condition:
        raise ConfigError(key, message)


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build the dataclass ``cls`` from a mapping, recursively and strictly."""
    if dataclasses.is_dataclass(data) and isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping for {cls.__name__}, got {_kind(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            _join(path, str(unknown[0])),
            f"unknown key; expected one of {', '.join(sorted(fields))}",
        )
    values = {}
    for name, value in data.items():
        values[name] = _convert(hints[name], value, _join(path, name))
    missing = [
        n
        for n, f in fields.items()
        if n not in values
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(_join(path, missing[0]), "required key is missing")
    try:
        return cls(**values)
    except ConfigError as err:
        raise err.within(path) from None
    except (ValueError, TypeError) as err:
        raise ConfigError(path, str(err)) from None


def to_dict(obj: Any) -> Any:
    """Plain data (dicts, lists, scalars) of a config dataclass; ``from_dict`` inverts it."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file into plain data, with errors that name the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", f"config file not found: {path}")
    try:
        return yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError("", f"{path}: not valid YAML ({err})") from None


def _convert(hint: Any, value: Any, path: str) -> Any:
    origin = get_origin(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        options = get_args(hint)
        if value is None and type(None) in options:
            return None
        tagged = _tagged_options(options)
        if tagged and isinstance(value, dict):
            if value.get("type") not in tagged:
                expected = ", ".join(map(repr, tagged))
                raise ConfigError(
                    _join(path, "type"), f"expected one of {expected}, got {value.get('type')!r}"
                )
            return from_dict(tagged[value["type"]], value, path)
        members = [o for o in options if o is not type(None)]
        if len(members) == 1:  # X | None: X's own errors, with their item paths
            return _convert(members[0], value, path)
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(option, value, path)
            except ConfigError as err:
                errors.append(err.message)
        raise ConfigError(path, " or ".join(errors))
    if origin is Literal:
        allowed = get_args(hint)
        if value not in allowed:
            raise ConfigError(
                path, f"expected one of {', '.join(map(repr, allowed))}, got {value!r}"
            )
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_kind(value)}")
        args = get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(path, f"expected a list of {len(args)} items, got {len(value)}")
            items = [_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item = args[0] if args else Any
            items = [_convert(item, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, path)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {_kind(value)}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {_kind(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_kind(value)}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_kind(value)}")
        return value
    raise TypeError(f"{path}: unsupported config type {hint!r}")


def _tagged_options(options) -> dict[str, type]:
    """For a union of dataclasses that each fix ``type`` to one literal: literal -> class."""
    tagged = {}
    for option in options:
        if not dataclasses.is_dataclass(option):
            return {}
        hint = typing.get_type_hints(option).get("type")
        if get_origin(hint) is not Literal or len(get_args(hint)) != 1:
            return {}
        tagged[get_args(hint)[0]] = option
    return tagged


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}" if not isinstance(value, dict) else "a mapping"
