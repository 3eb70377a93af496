"""The ``plant`` block of a config, and :func:`build_plant`, the one way to build its plant.

Both configs read the same block: a registered plant ``type``, the sampling
period ``dt`` and the plant's settings ``params`` (:class:`PlantBlock`). An
experiment's block (:class:`PlantConfig`) adds the run's keys: the simulation's
``n_substeps``, the ``initial_state`` and the ``measurement``. A training config's
block is the shared part alone; it refuses the run's keys by name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolbox import registry
from toolbox.config_blocks import lookup
from toolbox.config_loader import ConfigError, config_fields, convert, load_fields, require, to_dict
from toolbox.measurement import MeasurementSettings
from toolbox.models.base import Plant


@dataclass(frozen=True)
class PlantBlock:
    """A plant: its registered type, sampling period and settings (a training config's block).

    Attributes
    ----------
    type : str
        Registered plant name (``robot_arm``, ``urdf``, ``mujoco``, plugins' names).
    dt : float
        Sampling period, s.
    params : settings dataclass of the plant type
        The plant's settings (for ``robot_arm``: ArmParams); the type's defaults if
        not given. Given as ``params: {...}`` or flat beside ``type``
        (``{type: urdf, urdf: arm.urdf}``).
    """

    type: str = "robot_arm"
    dt: float = 0.015
    params: Any = None

    def __post_init__(self):
        require(self.dt > 0, "dt", f"must be > 0 s, got {self.dt}")
        object.__setattr__(self, "params", plant_params(self.type, self.params))

    @classmethod
    def __config_load__(cls, data: Any, path: str) -> PlantBlock:
        if isinstance(data, dict):
            own = set(config_fields(cls))
            for key in RUN_KEYS:
                if key in data and key not in own:
                    raise ConfigError(_join(path, key), RUN_KEYS[key])
        return load_plant_block(cls, data, path)


#: Keys of an experiment's plant block that a training config's refuses, with the reason.
RUN_KEYS = {
    key: f"a key of an experiment's plant block; a training config's takes type, dt, params{extra}"
    for key, extra in (
        ("n_substeps", " (its sub-steps are data.n_substeps)"),
        ("initial_state", ""),
        ("measurement", ""),
    )
}


@dataclass(frozen=True)
class PlantConfig(PlantBlock):
    """The simulated plant of an experiment: :class:`PlantBlock` and the run's keys.

    Attributes
    ----------
    type, dt, params
        As in :class:`PlantBlock`.
    n_substeps : int
        RK4 sub-steps per sample of the plant simulation.
    initial_state : tuple of float or None
        State at t = 0 (plant units); zeros if None. Its length is checked
        against the plant when it is built.
    measurement : MeasurementSettings or None
        The sensors (:mod:`toolbox.measurement`); None: the controller gets the
        exact full state (not written to the dumped config).
    """

    n_substeps: int = 20
    initial_state: tuple[float, ...] | None = None
    measurement: MeasurementSettings | None = None

    def __post_init__(self):
        super().__post_init__()
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")

    def __config_dump__(self) -> dict:
        data = {name: to_dict(getattr(self, name)) for name in _DUMP_ORDER}
        if self.measurement is None:  # configs without sensors dump as they always did
            del data["measurement"]
        return data


#: The experiment block's keys in the order they are written.
_DUMP_ORDER = ("type", "dt", "n_substeps", "params", "initial_state", "measurement")


def build_plant(
    block: PlantBlock,
    faults: tuple = (),
    base_dir: str | Path | None = None,
    n_substeps: int | None = None,
) -> Plant:
    """The plant of a ``plant`` block, with ``faults`` (its actuator faults act on it).

    Parameters
    ----------
    block : PlantBlock
        The block (an experiment's :class:`PlantConfig` or a training config's).
    faults : tuple of fault settings
        The config's faults (a training config has none); the plant keeps the
        ones that act on it and checks them.
    base_dir : str, Path or None
        The config file's folder: a relative file name in ``params`` resolves against it.
    n_substeps : int or None
        RK4 sub-steps per sample; default the block's ``n_substeps`` (20 if it has none).

    Raises
    ------
    ConfigError
        At ``plant...`` if the plant cannot be built, at ``faults[i]...`` if a
        fault does not fit it.
    """
    if n_substeps is None:
        n_substeps = getattr(block, "n_substeps", 20)
    folder = Path(base_dir) if base_dir else None
    ctx = registry.BuildContext(base_dir=folder, dt=block.dt, faults=faults, n_substeps=n_substeps)
    try:
        return registry.build("plants", block.params, ctx)
    except ConfigError as err:
        if err.path.startswith("faults["):
            raise
        raise err.within("plant") from None
    except ValueError as err:
        raise ConfigError("plant", str(err)) from None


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
