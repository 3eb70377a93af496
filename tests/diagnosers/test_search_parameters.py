"""The gain search's parameters, declared once for the search and the adaptive wrapper."""

import dataclasses

import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError, to_dict
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.diagnosers.search import SEARCH_KEYS, SearchParameters, SearchSettings


def wrapper(**keys) -> dict:
    return {"controller": {"wrappers": [{"type": "adaptive", **keys}]}}


def test_both_settings_carry_the_one_declaration():
    assert SEARCH_KEYS == (
        "n_samples",
        "n_consecutive",
        "step_init",
        "gain_min",
        "gain_max",
        "alarm_threshold",
        "alarm_samples",
        "compile",
    )
    assert issubclass(AdaptiveSettings, SearchParameters)
    assert issubclass(SearchSettings, SearchParameters)
    own = {f.name for f in dataclasses.fields(SearchParameters)}
    for cls, extra in (
        (AdaptiveSettings, {"type", "actuators", "diagnoser"}),
        (SearchSettings, {"actuators"}),
    ):
        assert {f.name for f in dataclasses.fields(cls)} == own | extra
    # the one check: the same message for both, naming the key
    for cls in (AdaptiveSettings, SearchSettings, SearchParameters):
        with pytest.raises(ConfigError, match=r"^n_samples: must be >= 1, got 0"):
            cls(n_samples=0)
        with pytest.raises(ConfigError, match=r"^gain_min: need 0 < gain_min < 1 < gain_max"):
            cls(gain_max=0.9)


def test_the_flat_keys_load_dump_and_build_as_before():
    # the Python API and the config give the same settings, the search's keys flat
    config = ExperimentConfig.from_dict(wrapper(n_samples=30, compile=False))
    (settings,) = config.controller.wrappers
    assert settings == AdaptiveSettings(n_samples=30, compile=False)
    assert settings.diagnoser == SearchSettings()
    dumped = config.to_dict()["controller"]["wrappers"][0]
    assert list(dumped) == ["type", "actuators", *SEARCH_KEYS, "diagnoser"]
    assert dumped["n_samples"] == 30 and dumped["diagnoser"] == "search"
    assert ExperimentConfig.from_dict(config.to_dict()) == config
    # the reporting-only search writes its own keys after type and actuators
    alone = ExperimentConfig.from_dict({"controller": {"diagnoser": {"type": "search"}}})
    assert to_dict(alone.controller)["diagnoser"] == "search"  # the defaults: its name
    watched = ExperimentConfig.from_dict(
        {"controller": {"diagnoser": {"type": "search", "n_samples": 7}}}
    )
    assert list(watched.to_dict()["controller"]["diagnoser"]) == [
        "type",
        "actuators",
        *SEARCH_KEYS,
    ]


def test_a_search_key_under_the_wrappers_diagnoser_is_an_error_naming_its_place():
    with pytest.raises(
        ConfigError,
        match=r"^controller\.wrappers\[0\]\.diagnoser\.n_samples: the adaptive wrapper's "
        r"search takes its n_samples from the wrapper: give n_samples beside type: adaptive",
    ):
        ExperimentConfig.from_dict(wrapper(diagnoser={"type": "search", "n_samples": 30}))
    with pytest.raises(
        ConfigError,
        match=r"^controller\.wrappers\[0\]\.diagnoser\.step_init: given both as step_init "
        r"and as diagnoser\.step_init; give it once",
    ):
        ExperimentConfig.from_dict(
            wrapper(step_init=0.05, diagnoser={"type": "search", "step_init": 0.01})
        )
    with pytest.raises(ConfigError, match=r"^controller\.wrappers\[0\]\.diagnoser\.actuators: "):
        ExperimentConfig.from_dict(wrapper(diagnoser={"type": "search", "actuators": [1]}))
    with pytest.raises(  # the wrapper always has actuators: not "given both"
        ConfigError, match=r"\.diagnoser\.actuators: the adaptive wrapper's search takes its"
    ):
        ExperimentConfig.from_dict(
            wrapper(actuators=[0], diagnoser={"type": "search", "actuators": [1]})
        )
    with pytest.raises(ConfigError, match=r"^diagnoser\.compile: "):
        AdaptiveSettings(diagnoser=SearchSettings(compile=False))


@pytest.mark.parametrize("key, value", [("n_samples", 40), ("step_init", 0.05), ("compile", False)])
def test_a_search_key_beside_another_diagnoser_is_refused_naming_it(key, value):
    """The search's keys would go unused with ``diagnoser: momentum``: an error, not silence."""
    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict(wrapper(diagnoser="momentum", **{key: value}))
    assert err.value.path == f"controller.wrappers[0].{key}"
    assert "'momentum'" in str(err.value) and "diagnoser: search" in str(err.value)
    # at its default it is the same config as without it, and loads
    default = getattr(SearchParameters(), key)
    assert ExperimentConfig.from_dict(wrapper(diagnoser="momentum", **{key: default}))
