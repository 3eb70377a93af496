"""Typed, frozen config dataclasses from YAML: one strict loader for every component.

Each config class is a frozen dataclass whose ``__post_init__`` checks its own
values with :func:`require`. :func:`from_dict` builds it from plain data
(YAML), rejects unknown keys and wrong types, and prefixes every error with
the key path, for example ``controller.nmpc.horizon: must be >= control_horizon``.

Two extension points serve the registries (:mod:`toolbox.registry`) without
this module knowing them: a field hinted ``Annotated[Any, Tagged(...)]`` is a
mapping whose ``type`` key picks its settings class, and a class may define
``__config_load__(data, path)`` / an object ``__config_dump__()`` to take over
its own loading and dumping. Fields with ``metadata={"config": False}`` are not
config keys (neither read nor written).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args, get_origin

import yaml

#: Top-level key of a saved config naming the folder its relative paths resolve against.
RELATIVE_TO = "relative_to"
#: Field metadata key: ``to_dict`` leaves the field out while it has its default (a setting
#: added later, so that the configs without it dump, and hash to run ids, as before).
OMIT_DEFAULT = "omit_default"
#: ``Annotated[float, UNBOUNDED]``: a config number that may be -inf or inf (``.inf`` in
#: YAML: no limit); every other config number must be finite.
UNBOUNDED = "unbounded"

T = TypeVar("T")


def config_yaml(data: dict, relative_to: str | None = None) -> str:
    """A config dict as YAML (keys in order); with ``relative_to``, first the top-level
    :data:`RELATIVE_TO` line naming the folder its relative paths resolve against."""
    text = yaml.safe_dump(data, sort_keys=False)
    return text if relative_to is None else yaml.safe_dump({RELATIVE_TO: relative_to}) + text


def resolve_path(name: str | Path, base_dir: str | Path | None) -> Path:
    """A file named in a config: ``~`` expanded, and a relative name taken from
    ``base_dir`` (the config file's folder; None: the working folder)."""
    path = Path(name).expanduser()
    if path.is_absolute() or base_dir is None:
        return path
    return Path(base_dir) / path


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


@dataclass(frozen=True)
class Tagged:
    """Hint marker: a mapping whose ``type`` key (or ``default``) names its settings class.

    Parameters
    ----------
    resolve : callable
        ``resolve(name) -> settings class``; raises ConfigError (no key path)
        for an unknown name.
    name_of : callable
        ``name_of(settings class) -> name``, for dumping.
    default : str, optional
        Name used when the mapping has no ``type`` key; else ``type`` is required.
    """

    resolve: Callable[[str], type]
    name_of: Callable[[type], str]
    default: str | None = None

    def load(self, value: Any, path: str) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return value
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {_kind(value)}")
        name = value.get("type", self.default)
        if name is None:
            raise ConfigError(_join(path, "type"), "required key is missing")
        if not isinstance(name, str):
            raise ConfigError(_join(path, "type"), f"expected a string, got {_kind(name)}")
        try:
            cls = self.resolve(name)
        except ConfigError as err:
            raise err.within(_join(path, "type")) from None
        if "type" not in config_fields(cls):
            value = {k: v for k, v in value.items() if k != "type"}
        return from_dict(cls, value, path)

    def dump(self, obj: Any) -> Any:
        data = to_dict(obj)
        if isinstance(data, dict) and "type" not in data:
            data = {"type": self.name_of(type(obj)), **data}
        return data


def config_fields(cls: type) -> dict[str, dataclasses.Field]:
    """The fields of a config dataclass that are config keys, by name."""
    return {f.name: f for f in dataclasses.fields(cls) if f.init and f.metadata.get("config", True)}


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build the dataclass ``cls`` from a mapping, recursively and strictly."""
    if dataclasses.is_dataclass(data) and isinstance(data, cls):
        return data
    if hasattr(cls, "__config_load__"):
        return cls.__config_load__(data, path)
    return load_fields(cls, data, path)


def load_fields(cls: type[T], data: Any, path: str = "", **extra) -> T:
    """The generic body of :func:`from_dict`; ``extra`` are passed to ``cls`` as they are."""
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping for {cls.__name__}, got {_kind(data)}")
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = config_fields(cls)
    unknown = sorted((k for k in data if k not in fields), key=str)  # YAML keys may be numbers
    if unknown:
        raise ConfigError(
            _join(path, str(unknown[0])),
            f"unknown key; expected one of {', '.join(sorted(fields))}",
        )
    values = {}
    for name, value in data.items():
        values[name] = convert(hints[name], value, _join(path, name))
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
        return cls(**values, **extra)
    except ConfigError as err:
        raise err.within(path) from None
    except (ValueError, TypeError) as err:
        raise ConfigError(path, str(err)) from None


def to_dict(obj: Any) -> Any:
    """Plain data (dicts, lists, scalars) of a config dataclass; ``from_dict`` inverts it."""
    if hasattr(obj, "__config_dump__") and not isinstance(obj, type):
        return obj.__config_dump__()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dump_fields(obj)
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def dump_fields(obj: Any) -> dict:
    """The generic body of :func:`to_dict` for a config dataclass (for a
    ``__config_dump__`` that changes only part of it): its config keys in field order."""
    hints = typing.get_type_hints(type(obj), include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(obj)}
    return {
        name: _dump(hints[name], getattr(obj, name))
        for name in config_fields(type(obj))
        if not (
            fields[name].metadata.get(OMIT_DEFAULT) and getattr(obj, name) == fields[name].default
        )
    }


def _dump(hint: Any, value: Any) -> Any:
    """``to_dict`` of a field value, adding the ``type`` key of :class:`Tagged` values."""
    if get_origin(hint) is Annotated:
        tag = next((a for a in get_args(hint)[1:] if isinstance(a, Tagged)), None)
        if tag is not None and value is not None:
            return tag.dump(value)
        return _dump(get_args(hint)[0], value)
    if get_origin(hint) in (tuple, list) and isinstance(value, (list, tuple)):
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_dump(args[0], v) for v in value]
    return to_dict(value)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file into plain data, with errors that name the file."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError("", f"{path} is a directory, not a config file")
    if not path.is_file():
        raise ConfigError("", f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError("", f"{path}: not valid YAML ({err})") from None
    if data is None:  # nothing but blanks and comments: a mistake, not "every default"
        raise ConfigError("", f"{path}: the file is empty (write {{}} for every default)")
    return data


def convert(hint: Any, value: Any, path: str) -> Any:
    origin = get_origin(hint)
    if hint is Any:
        return value
    if origin is Annotated:
        tag = next((a for a in get_args(hint)[1:] if isinstance(a, Tagged)), None)
        if UNBOUNDED in get_args(hint)[1:] and isinstance(value, float) and math.isinf(value):
            return value
        if tag is None:
            return convert(get_args(hint)[0], value, path)
        return tag.load(value, path)
    if origin in (typing.Union, types.UnionType):
        options = get_args(hint)
        if value is None and type(None) in options:
            return None
        members = [o for o in options if o is not type(None)]
        if len(members) == 1:  # X | None: X's own errors, with their item paths
            return convert(members[0], value, path)
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return convert(option, value, path)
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
            items = [convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item = args[0] if args else Any
            items = [convert(item, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {_kind(value)}")
        key_hint, value_hint = get_args(hint) or (Any, Any)
        return {
            convert(key_hint, k, path): convert(value_hint, v, _join(path, str(k)))
            for k, v in value.items()
        }
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, path)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {_kind(value)}")
        if not math.isfinite(value):  # .inf, .nan: no config number may be one
            raise ConfigError(path, f"expected a finite number, got {value}")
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


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}" if not isinstance(value, dict) else "a mapping"
