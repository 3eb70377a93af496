"""Registries of the toolbox's components: role -> name -> settings class.

The YAML ``type:`` fields (and the ``controller.predictor`` / ``optimizer``
names) resolve here; the strict loader validates a component's block against
its registered settings class, and the assembly builds the component with
:func:`build`: ``settings.build(ctx)``, ``ctx`` a :class:`BuildContext` with
what the role needs. Built-ins register the same way third-party code does:
an entry point in group ``ftnmpc.<role>`` whose name is the component's name
and whose object is its settings class, loaded on its first lookup (so
importing this module stays cheap), or a call to :func:`register` in a module
listed under ``plugins:`` in an experiment config.

What ``settings.build(ctx)`` gets, per role (and the config key that names it):

* ``plants``: ``ctx.dt``, ``ctx.faults``, ``ctx.n_substeps``, ``ctx.base_dir``
  (``plant.type``)
* ``predictors``: ``ctx.plant``, ``ctx.base_dir`` (``controller.predictor``)
* ``optimizers``: nothing (``controller.optimizer``)
* ``controllers``: ``ctx.plant``, ``ctx.predictor``, ``ctx.optimizer`` and
  ``ctx.config`` (the ExperimentConfig: time budget, delay) (``controller.type``)
* ``wrappers``: ``ctx.inner``, the controller it wraps (``controller.wrappers[i].type``)
* ``estimators``: ``ctx.predictor``, ``ctx.sensors`` (``controller.estimator.type``)
* ``faults``, ``references``: the settings class is the component itself; no
  build. A fault that subclasses :class:`toolbox.models.faults.SensorFault`
  (``sensor_bias``, ``sensor_drift``) acts on the measured output ``sensor``,
  the others on the plant.
* ``diagnosers``: ``ctx.plant``, ``ctx.inner`` (the controller it watches)
  (``controller.diagnoser``, ``controller.wrappers[i].diagnoser``)

``base_dir`` is the folder of the config file (None for configs built in
Python): relative file names in settings resolve against it. A build raises
:class:`~toolbox.config_loader.ConfigError` with a key path relative to its
settings block (``model``), which the assembly prefixes (``controller.fcc.model``).
The names of predictors, optimizers and controllers share one namespace: each
names an options block of the ``controller`` config.

Example::

    from toolbox import registry

    @dataclass(frozen=True)
    class PendulumParams:
        mass: float = 1.0

        def build(self, ctx):
            return Pendulum(self, dt=ctx.dt, faults=ctx.faults, n_substeps=ctx.n_substeps)

    registry.register("plants", "pendulum", PendulumParams)

The older form ``register(role, name, factory, settings)``, a factory with the
role's positional signature (plants: ``factory(settings, dt=, faults=,
n_substeps=)``; predictors: ``factory(settings, plant, base_dir)``; optimizers:
``factory(settings)``; wrappers: ``factory(inner, settings)``; controllers:
``factory(config, plant)``; estimators: ``factory(settings, predictor,
sensors)``; diagnosers: ``factory(settings, plant, controller)``), is still taken.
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
from typing import Any

from toolbox.config_loader import ConfigError, Tagged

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
#: Roles whose settings class is the component itself (nothing to build).
_UNBUILT = frozenset({"faults", "references"})


@dataclass(frozen=True)
class BuildContext:
    """What a settings class may need to build its component (see the module docstring).

    Attributes
    ----------
    base_dir : Path or None
        Folder of the config file: relative file names resolve against it.
    dt : float or None
        Sampling period, s (plants).
    faults : tuple
        The config's faults, plant and sensor ones, in order (plants keep theirs).
    n_substeps : int
        RK4 sub-steps of a plant simulation.
    plant : Plant or None
        The plant (predictors, controllers).
    predictor, optimizer : Predictor, Optimizer or None
        The controller's prediction model and optimizer (controllers, estimators).
    inner : Controller or None
        The controller a wrapper wraps.
    sensors : Measurement or None
        What an estimator reads.
    config : ExperimentConfig or None
        The whole config (controllers).
    """

    base_dir: Path | None = None
    dt: float | None = None
    faults: tuple = ()
    n_substeps: int = 20
    plant: Any = None
    predictor: Any = None
    optimizer: Any = None
    inner: Any = None
    sensors: Any = None
    config: Any = None


@dataclass(frozen=True)
class Entry:
    """A component registered the older way: a factory with the role's signature.

    Attributes
    ----------
    factory : callable
        Builds the component (signatures per role in the module docstring).
    settings : type
        Frozen dataclass of the component's options; ``settings()`` must give
        the defaults.
    """

    factory: Callable
    settings: type


_entries: dict[str, dict[str, type]] = {role: {} for role in ROLES}
_factories: dict[str, dict[str, Callable]] = {role: {} for role in ROLES}  # the older form
_discovered: dict[str, dict] = {}
_plugins: set[str] = set()


def register(role: str, name: str, *component) -> type:
    """Register ``name`` for ``role``: ``register(role, name, settings)`` or the older
    ``register(role, name, factory, settings)``; returns the settings class.

    Registering the same component again is a no-op; the same component is also one
    defined again by the same code (a plugin module imported again, a notebook cell
    run twice): it replaces the old one.

    Raises
    ------
    ValueError
        If ``name`` is taken by a different component.
    TypeError
        If the settings class of the new form has no ``build`` method (roles that build).
    """
    if len(component) == 1:
        (settings,), factory = component, None
        if role not in _UNBUILT and not callable(getattr(settings, "build", None)):
            raise TypeError(
                f"{_SINGULAR[role]} {name!r}: {settings.__name__} needs a build(ctx) method "
                "(or register(role, name, factory, settings))"
            )
    elif len(component) == 2:
        factory, settings = component
    else:
        raise TypeError("register(role, name, settings) or register(role, name, factory, settings)")
    table = _table(role)
    if name in table:
        old = (_factories[role].get(name), table[name])
        if old != (factory, settings) and _source(*old) != _source(factory, settings):
            raise ValueError(
                f"{_SINGULAR[role]} {name!r} is already registered ({_describe(*old)}); "
                f"cannot register {_describe(factory, settings)}"
            )
    table[name] = settings
    if factory is None:
        _factories[role].pop(name, None)
    else:
        _factories[role][name] = factory
    return settings


@contextmanager
def scoped() -> Iterator[None]:
    """Undo every registration and plugin import made inside the ``with`` block.

    For tests and notebooks: ``with registry.scoped(): register(...)`` leaves the
    registry as it was (the plugin modules stay imported in ``sys.modules``).
    """
    tables = {role: dict(table) for role, table in _entries.items()}
    factories = {role: dict(table) for role, table in _factories.items()}
    plugins = set(_plugins)
    try:
        yield
    finally:
        for saved, current in ((tables, _entries), (factories, _factories)):
            for role, table in current.items():
                table.clear()
                table.update(saved[role])
        _plugins.clear()
        _plugins.update(plugins)


def get(role: str, name: str) -> type:
    """The settings class of ``name``; ``ConfigError`` listing the registered names if unknown."""
    table = _table(role)
    if name not in table and name in _entry_points(role):
        loaded = _entry_points(role)[name].load()
        if isinstance(loaded, Entry):
            register(role, name, loaded.factory, loaded.settings)
        elif isinstance(loaded, type):
            register(role, name, loaded)
        else:
            raise TypeError(
                f"entry point {name!r} of group ftnmpc.{role} must name a settings class, "
                f"got {type(loaded).__name__}"
            )
    if name not in table:
        registered = ", ".join(names(role)) or "none (is ftnmpc installed? pip install -e .)"
        raise ConfigError("", f"unknown {_SINGULAR[role]} {name!r}; registered: {registered}")
    return table[name]


def build(role: str, settings: Any, ctx: BuildContext) -> Any:
    """The component of ``settings`` (an instance of a registered settings class) in ``ctx``."""
    name = name_of(role, type(settings))
    factory = _factories[role].get(name)
    if factory is None:
        return settings.build(ctx)
    if role == "plants":
        return factory(settings, dt=ctx.dt, faults=ctx.faults, n_substeps=ctx.n_substeps)
    if role == "predictors":
        return factory(settings, ctx.plant, ctx.base_dir)
    if role == "optimizers":
        return factory(settings)
    if role == "wrappers":
        return factory(ctx.inner, settings)
    if role == "controllers":
        return factory(ctx.config, ctx.plant)
    if role == "estimators":
        return factory(settings, ctx.predictor, ctx.sensors)
    if role == "diagnosers":
        return factory(settings, ctx.plant, ctx.inner)
    return factory(settings, ctx)  # a role added later: the new signature


def names(role: str) -> list[str]:
    """Registered names of ``role``, sorted (entry points are listed, not loaded)."""
    return sorted(set(_table(role)) | set(_entry_points(role)))


def name_of(role: str, settings: type) -> str:
    """The name under which the settings class ``settings`` is registered for ``role``."""
    for name in names(role):
        if get(role, name) is settings:
            return name
    raise LookupError(f"{settings.__name__} is not the settings of any registered {role}")


def tagged(role: str, default: str | None = None) -> Tagged:
    """A config field whose ``type`` key names a component of ``role`` (``default`` when absent)."""
    return Tagged(
        resolve=lambda name: get(role, name),
        name_of=lambda cls: name_of(role, cls),
        default=default,
    )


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


def _source(*objects) -> tuple[str, ...]:
    """Where a component's factory and settings are defined (module and qualified name)."""
    return tuple(
        f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', repr(obj))}"
        for obj in objects
        if obj is not None
    )


def _describe(factory, settings) -> str:
    if factory is None:
        return settings.__name__
    name = getattr(factory, "__qualname__", repr(factory))
    return f"{name} with {settings.__name__}"
