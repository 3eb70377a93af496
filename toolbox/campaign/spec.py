"""Sweep files: a base experiment, overrides, a grid and random samples, variants -> runs.

A sweep file (YAML)::

    base: ../configs/nominal_fault_sqp.yaml        # relative to the sweep file
    set: {duration: 40.0}                          # overrides for every run
    grid:                                          # Cartesian product
      faults.0.gain: [0.3, 0.6, 0.9]
      faults.0.start_time: [5.0, 15.0]
    random:                                        # more scenarios, beside the grid
      n: 20
      seed: 1
      uniform: {faults.0.gain: [0.2, 0.9]}
      choice: {faults.0.actuator: [0, 1]}
    variants:                                      # every scenario under every variant
      nominal: {}
      adaptive: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
    save: metrics                                  # or full (also result.npz/.json)

Keys are dotted paths into the experiment config, list items by index
(``faults.0.gain``). A run's config is the base, then ``set``, then the
variant, then the scenario's values (so a swept key may refine what the
variant sets, for example ``controller.wrappers.0.n_samples``). Every run's
config is validated by :meth:`ExperimentConfig.from_dict` when the sweep is
loaded; an error names the run (variant and scenario) and the key.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError, load_yaml

SAVE_MODES = ("metrics", "full")
_TOP_KEYS = ("base", "set", "grid", "random", "variants", "save")
_RANDOM_KEYS = ("n", "seed", "uniform", "choice")


@dataclass(frozen=True)
class Run:
    """One closed-loop run of a sweep, as plain data.

    Attributes
    ----------
    run_id : str
        Content hash of ``config`` and the toolbox version (16 hex digits).
    variant : str
        Name of the sweep variant.
    scenario : dict
        The swept values of this run, dotted key -> value.
    config : dict
        The resolved, validated experiment config (``ExperimentConfig.to_dict()``).
    """

    run_id: str
    variant: str
    scenario: dict
    config: dict

    @property
    def label(self) -> str:
        values = ", ".join(f"{k}={v}" for k, v in self.scenario.items())
        return f"variant {self.variant!r}, scenario {{{values}}}"


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep: its runs (in a fixed order), save mode, swept axes and source file.

    ``base_dir``: the folder the base config's relative paths (URDF, model and
    plugin files) resolve against, passed to every run; not part of a run's id.
    """

    runs: tuple[Run, ...]
    save: str
    axes: dict
    variants: tuple[str, ...]
    source: str = ""
    base_dir: str | None = None


def canonical_json(data) -> str:
    """JSON with sorted keys and no spaces: equal data give equal text."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(config: dict, version: str | None = None) -> str:
    """Content hash (16 hex digits) of a resolved config dict and the toolbox version.

    The hash is of :func:`normalized`, not of the dict as dumped: a value equal
    to the default config's is left out, so neither key order, nor a setting
    given at its default, nor a new setting added with a default changes an id.
    """
    if version is None:
        import toolbox

        version = toolbox.__version__
    text = canonical_json({"config": normalized(config), "toolbox": version})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def normalized(config: dict, default: dict | None = None) -> dict:
    """``config`` (a resolved config dict) without the entries equal to ``default``'s
    (the default ExperimentConfig's dump), compared key by key through nested mappings;
    lists are compared whole."""
    if default is None:
        default = _default_config()
    out = {}
    for key, value in config.items():
        base = default.get(key, _MISSING)
        if isinstance(value, dict) and isinstance(base, dict):
            value = normalized(value, base)
            if value or key not in default:
                out[key] = value
        elif value != base:
            out[key] = value
    return out


_MISSING = object()


@functools.cache
def _default_config_json() -> str:
    return json.dumps(ExperimentConfig().to_dict(), sort_keys=True)


def _default_config() -> dict:
    return json.loads(_default_config_json())


def set_path(data: dict, key: str, value) -> None:
    """Set dotted ``key`` (list items by index, ``faults.0.gain``) in nested ``data`` in place.

    Missing mappings on the way are created (the config loader then rejects
    unknown keys); an index into something that is not a list, an index out of
    range or a key into a scalar raise :class:`ConfigError` naming ``key``.
    """
    parts = key.split(".")
    if not key or any(p == "" for p in parts):
        raise ConfigError(key, "not a valid dotted key path")
    node = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit():
                raise ConfigError(where, f"{'.'.join(parts[:depth])} is a list; expected an index")
            index = int(part)
            if index >= len(node):
                raise ConfigError(where, f"index {index} out of range (the list has {len(node)})")
            if last:
                node[index] = copy.deepcopy(value)
            else:
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = copy.deepcopy(value)
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        else:
            raise ConfigError(where, f"{'.'.join(parts[:depth])} is a value, not a mapping or list")


def load_sweep(path: str | Path, version: str | None = None) -> Sweep:
    """Read a sweep file and build and validate every run's config (nothing is written)."""
    path = Path(path)
    data = load_yaml(path)
    try:
        return expand(data, path.parent, version=version, source=str(path))
    except ConfigError as err:
        raise ConfigError(err.path, f"{err.message} (in {path})") from None


def expand(data, base_dir: Path, version: str | None = None, source: str = "") -> Sweep:
    """Sweep mapping -> :class:`Sweep`; ``base`` is read relative to ``base_dir``."""
    if not isinstance(data, dict):
        raise ConfigError("", "a sweep file must be a mapping")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise ConfigError(unknown[0], f"unknown sweep key; expected one of {', '.join(_TOP_KEYS)}")
    if "base" not in data or not isinstance(data["base"], str):
        raise ConfigError("base", "required: the path of the base experiment YAML")
    base_path = Path(base_dir) / data["base"]
    base_config = ExperimentConfig.from_yaml(base_path)
    base, folder = base_config.to_dict(), base_config.base_dir
    save = data.get("save", "metrics")
    if save not in SAVE_MODES:
        raise ConfigError("save", f"expected one of {', '.join(SAVE_MODES)}, got {save!r}")
    overrides = _mapping(data.get("set", {}), "set")
    grid = _mapping(data.get("grid", {}), "grid")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"grid.{key}", "expected a non-empty list of values")
    scenarios = [dict(zip(grid, point)) for point in itertools.product(*grid.values())]
    if "random" in data:
        scenarios = (scenarios if grid else []) + _random_scenarios(data["random"])
    variants = _mapping(data.get("variants", {"default": {}}), "variants")
    if not variants:
        raise ConfigError("variants", "needs at least one variant")
    for name, changes in variants.items():
        changes = _mapping(changes, f"variants.{name}")
        for key in changes:
            if any(key in scenario for scenario in scenarios):
                raise ConfigError(f"variants.{name}.{key}", "is also swept; a key is one or other")

    start = copy.deepcopy(base)
    for key, value in overrides.items():
        _apply(start, key, value, f"set.{key}", "every run")
    runs, seen = [], set()
    for scenario in scenarios:
        for name, changes in variants.items():
            run = _build_run(start, name, changes or {}, scenario, version, folder)
            if run.run_id not in seen:  # identical configs run once
                seen.add(run.run_id)
                runs.append(run)
    axes = _axes(grid, data.get("random"))
    return Sweep(tuple(runs), save, axes, tuple(variants), source, folder)


def _build_run(
    start: dict, variant: str, changes: dict, scenario: dict, version, base_dir: str | None
) -> Run:
    config = copy.deepcopy(start)
    label = Run("", variant, scenario, {}).label
    for key, value in changes.items():
        _apply(config, key, value, f"variants.{variant}.{key}", label)
    for key, value in scenario.items():
        _apply(config, key, value, key, label)
    if config.get("name") == start.get("name") and not any(k == "name" for k in changes):
        config["name"] = f"{start.get('name', 'experiment')}_{variant}"
    try:
        resolved = ExperimentConfig.load(config, base_dir=base_dir).to_dict()
    except ConfigError as err:
        raise ConfigError(err.path, f"{err.message} [run: {label}]") from None
    return Run(run_id(resolved, version), variant, dict(scenario), resolved)


def _apply(config: dict, key: str, value, where: str, label: str) -> None:
    try:
        set_path(config, key, value)
    except ConfigError as err:
        raise ConfigError(where, f"{err.message} [run: {label}]") from None


def _random_scenarios(spec) -> list[dict]:
    spec = _mapping(spec, "random")
    unknown = sorted(set(spec) - set(_RANDOM_KEYS))
    if unknown:
        raise ConfigError(f"random.{unknown[0]}", f"unknown key; expected one of {_RANDOM_KEYS}")
    n, seed = spec.get("n"), spec.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError("random.n", f"expected an integer >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError("random.seed", f"expected an integer, got {seed!r}")
    uniform = _mapping(spec.get("uniform", {}), "random.uniform")
    choice = _mapping(spec.get("choice", {}), "random.choice")
    if not uniform and not choice:
        raise ConfigError("random", "needs uniform or choice keys to draw")
    rng = np.random.default_rng(seed)
    columns = {}
    for key, bounds in uniform.items():
        ok = isinstance(bounds, list) and len(bounds) == 2
        if not ok or not all(_is_number(b) for b in bounds) or not bounds[0] <= bounds[1]:
            raise ConfigError(f"random.uniform.{key}", f"expected [low, high], got {bounds!r}")
        columns[key] = [float(v) for v in rng.uniform(bounds[0], bounds[1], n)]
    for key, options in choice.items():
        if not isinstance(options, list) or not options:
            raise ConfigError(f"random.choice.{key}", "expected a non-empty list of values")
        if key in columns:
            raise ConfigError(f"random.choice.{key}", "is also under random.uniform")
        columns[key] = [options[i] for i in rng.integers(0, len(options), n)]
    return [{key: values[i] for key, values in columns.items()} for i in range(n)]


def _axes(grid: dict, random) -> dict:
    """Swept key -> sorted distinct values (grid) or [low, high] (random uniform)."""
    axes = {key: list(values) for key, values in grid.items()}
    if isinstance(random, dict):
        for key, bounds in (random.get("uniform") or {}).items():
            axes.setdefault(key, list(bounds))
        for key, options in (random.get("choice") or {}).items():
            axes.setdefault(key, list(options))
    return axes


def _mapping(value, key: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(key, f"expected a mapping, got {type(value).__name__}")
    return value


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
