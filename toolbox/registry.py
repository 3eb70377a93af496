"""Registries of the toolbox's components: role -> name -> (factory, settings dataclass).

The YAML ``type:`` fields (and the ``controller.predictor`` / ``optimizer`` names)
resolve here; the strict loader validates a component's block against its
entry's ``settings`` dataclass. Built-ins register the same way third-party code
does: an entry point in group ``ftnmpc.<role>`` whose name is the component's
name and whose object is an :class:`Entry`, loaded on its first lookup (so
importing this module stays cheap), or a call to :func:`register` in a module
listed under ``plugins:`` in an experiment config.

Factory signatures, per role (and the config key that names the component):

* ``plants``: ``factory(settings, dt=, faults=, n_substeps=) -> Plant`` (``plant.type``);
  a factory that also takes ``base_dir=`` gets it (a plant read from a file)
* ``predictors``: ``factory(settings, plant, base_dir) -> Predictor``
  (``controller.predictor``)
* ``optimizers``: ``factory(settings) -> Optimizer`` (``controller.optimizer``)
* ``wrappers``: ``factory(inner, settings) -> Controller`` (``controller.wrappers[i].type``)
* ``controllers``: ``factory(config, plant) -> Controller``, ``config`` the whole
  ExperimentConfig (``controller.type``)
* ``faults``, ``references``: the settings class is the component itself
  (``faults[i].type``, ``reference.type``); factory is the class. A fault
  that subclasses :class:`toolbox.measurement.SensorFault` (``sensor_bias``,
  ``sensor_drift``) acts on the measured output ``sensor``, the others on the plant
* ``estimators``: ``factory(settings, predictor, measurement) -> Estimator``
  (``controller.estimator.type``)
* ``diagnosers``: ``factory(settings, plant, controller) -> Diagnoser``
  (``controller.diagnoser``, ``controller.wrappers[i].diagnoser``)

``base_dir`` is the folder of the config file (None for configs built in
Python): relative file names in settings resolve against it. A factory raises
:class:`~toolbox.config_loader.ConfigError` with a key path relative to its
settings block (``model``), which the assembly prefixes (``controller.fcc.model``).
The names of predictors, optimizers and controllers share one namespace: each
names an options block of the ``controller`` config.

Example::

    from toolbox import registry
    registry.register("plants", "pendulum", Pendulum, PendulumParams)
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from toolbox.config_loader import ConfigError

ROLES = (
    "plants",
    "predictors",
    "optimizers",
    "wrappers",
    "controllers",
    "faults",
    "references",
    "estimators",
    "diagnosers",
)
_SINGULAR = {role: role[:-1] for role in ROLES}


@dataclass(frozen=True)
class Entry:
    """One registered component.

    Attributes
    ----------
    factory : callable
        Builds the component (signature per role, see the module docstring).
    settings : type
        Frozen dataclass of the component's options; ``settings()`` must give
        the defaults.
    """

    factory: Callable
    settings: type


_entries: dict[str, dict[str, Entry]] = {role: {} for role in ROLES}
_discovered: dict[str, dict] = {}
_plugins: set[str] = set()


def register(role: str, name: str, factory: Callable, settings: type) -> Entry:
    """Register ``name`` for ``role``; registering the same entry again is a no-op.

    The same entry is also one defined again by the same code (a plugin module
    imported again, a notebook cell run twice): it replaces the old one.

    Raises
    ------
    ValueError
        If ``name`` is taken by a different entry.
    """
    entry = Entry(factory, settings)
    table = _table(role)
    old = table.get(name, entry)
    if old != entry and _source(old) != _source(entry):
        raise ValueError(
            f"{_SINGULAR[role]} {name!r} is already registered ({_describe(old)}); "
            f"cannot register {_describe(entry)}"
        )
    table[name] = entry
    return entry


@contextmanager
def scoped() -> Iterator[None]:
    """Undo every registration and plugin import made inside the ``with`` block.

    For tests and notebooks: ``with registry.scoped(): register(...)`` leaves the
    registry as it was (the plugin modules stay imported in ``sys.modules``).
    """
    tables = {role: dict(table) for role, table in _entries.items()}
    plugins = set(_plugins)
    try:
        yield
    finally:
        for role, table in _entries.items():
            table.clear()
            table.update(tables[role])
        _plugins.clear()
        _plugins.update(plugins)


def get(role: str, name: str) -> Entry:
    """The entry of ``name``; ``ConfigError`` listing the registered names if unknown."""
    table = _table(role)
    if name not in table and name in _entry_points(role):
        loaded = _entry_points(role)[name].load()
        if not isinstance(loaded, Entry):
            raise TypeError(
                f"entry point {name!r} of group ftnmpc.{role} must name an Entry, "
                f"got {type(loaded).__name__}"
            )
        table[name] = loaded
    if name not in table:
        registered = ", ".join(names(role)) or "none (is ftnmpc installed? pip install -e .)"
        raise ConfigError("", f"unknown {_SINGULAR[role]} {name!r}; registered: {registered}")
    return table[name]


def names(role: str) -> list[str]:
    """Registered names of ``role``, sorted (entry points are listed, not loaded)."""
    return sorted(set(_table(role)) | set(_entry_points(role)))


def name_of(role: str, settings: type) -> str:
    """The name under which the settings class ``settings`` is registered for ``role``."""
    for name in names(role):
        if get(role, name).settings is settings:
            return name
    raise LookupError(f"{settings.__name__} is not the settings of any registered {role}")


def load_plugins(modules: Iterable[str], base_dir: str | Path | None = None) -> None:
    """Import plugin modules (each calls :func:`register`), once each.

    Parameters
    ----------
    modules : iterable of str
        Module names (``mypackage.plants``) or paths of ``.py`` files, relative
        to ``base_dir`` (default: the working folder).
    base_dir : str or Path, optional
        Folder of the config file that lists the plugins.

    Raises
    ------
    ConfigError
        Key ``plugins[i]``, if a module cannot be imported or raises.
    """
    for i, module in enumerate(modules):
        key = f"plugins[{i}]"
        if module.endswith(".py"):
            path = Path(module)
            if not path.is_absolute():
                path = Path(base_dir or ".") / path
            ident = str(path.resolve())
        else:
            path, ident = None, module
        if ident in _plugins:
            continue
        try:
            if path is None:
                importlib.import_module(module)
            else:
                _import_file(path)
        except ConfigError:
            raise
        except Exception as err:  # a plugin may fail in any way; name it
            raise ConfigError(key, f"cannot load plugin {module!r}: {err!r}") from None
        _plugins.add(ident)


def _import_file(path: Path) -> None:
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    name = f"ftnmpc_plugin_{zlib.crc32(str(path.resolve()).encode()):08x}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def _table(role: str) -> dict[str, Entry]:
    if role not in _entries:
        raise ValueError(f"unknown role {role!r}; roles: {', '.join(ROLES)}")
    return _entries[role]


def _entry_points(role: str) -> dict:
    if role not in _discovered:
        _discovered[role] = {ep.name: ep for ep in entry_points(group=f"ftnmpc.{role}")}
    return _discovered[role]


def _source(entry: Entry) -> tuple[str, ...]:
    """Where an entry's factory and settings are defined (module and qualified name)."""
    return tuple(
        f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', repr(obj))}"
        for obj in (entry.factory, entry.settings)
    )


def _describe(entry: Entry) -> str:
    factory = getattr(entry.factory, "__qualname__", repr(entry.factory))
    return f"{factory} with {entry.settings.__name__}"
