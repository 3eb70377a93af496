"""Property tests of the config loader: malformed data gives a ConfigError, never another exception.

Configs are generated two ways: random YAML-like data (nested mappings, lists,
scalars), and valid configs with one thing broken (a value replaced by random
data, an unknown key added, a key removed, a value wrapped in a list or a
mapping). ``plugins`` is never generated: its strings are imported as modules.
"""

import copy

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolbox.config import ControllerConfig, ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.presets import paper_configs

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: YAML scalars, including the ones YAML gives for odd text (None, inf, nan, huge ints).
SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
#: Keys as YAML may give them: text mostly, sometimes numbers, booleans or null.
KEYS = st.text(max_size=12).filter(lambda k: k != "plugins") | st.integers() | st.booleans()
YAML_LIKE = st.recursive(
    SCALARS,
    lambda children: st.lists(children, max_size=4) | st.dictionaries(KEYS, children, max_size=4),
    max_leaves=20,
)


def _valid_configs() -> list[dict]:
    paper = paper_configs("analytic", "sqp", duration=1.0)
    configs = [ExperimentConfig().to_dict(), paper["adaptive"].to_dict()]
    robust = paper["robust"].replace(
        controller=ControllerConfig(optimizer="ipopt", wrappers=paper["robust"].controller.wrappers)
    )
    configs.append(robust.to_dict())
    with_budget = ExperimentConfig.from_dict({"controller": {"time_budget": 0.005}})
    configs.append(with_budget.to_dict())
    return configs


VALID = _valid_configs()


def _paths(data, prefix=()):
    """Every key path of nested mappings and lists, ``plugins`` excluded."""
    yield prefix
    if isinstance(data, dict):
        for key, value in data.items():
            if key != "plugins":
                yield from _paths(value, (*prefix, key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from _paths(value, (*prefix, i))


def _set(data, path, value):
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value


def _get(data, path):
    for key in path:
        data = data[key]
    return data


def load(data):
    """``ExperimentConfig.from_dict``; only a ConfigError may come out."""
    try:
        return ExperimentConfig.from_dict(data)
    except ConfigError as err:
        assert str(err)  # a message, with its key path when there is one
        return err


@SETTINGS
@given(YAML_LIKE)
def test_random_data_gives_a_config_or_a_config_error(data):
    result = load(data)
    if not isinstance(data, dict):
        assert isinstance(result, ConfigError)


@SETTINGS
@given(st.data())
def test_a_value_replaced_by_random_data_gives_a_config_or_a_config_error(data):
    config = copy.deepcopy(data.draw(st.sampled_from(VALID)))
    path = data.draw(st.sampled_from(list(_paths(config))[1:]))
    _set(config, path, data.draw(YAML_LIKE))
    load(config)


@SETTINGS
@given(st.data())
def test_an_unknown_key_is_a_config_error_naming_it(data):
    config = copy.deepcopy(data.draw(st.sampled_from(VALID)))
    mappings = [p for p in _paths(config) if isinstance(_get(config, p), dict)]
    path = data.draw(st.sampled_from(mappings))
    key = "zz_" + data.draw(st.text(max_size=8))
    _get(config, path)[key] = data.draw(YAML_LIKE)
    result = load(config)
    assert isinstance(result, ConfigError)
    assert key in str(result)


@SETTINGS
@given(st.data())
def test_a_removed_wrapped_or_nested_value_gives_a_config_or_a_config_error(data):
    config = copy.deepcopy(data.draw(st.sampled_from(VALID)))
    path = data.draw(st.sampled_from(list(_paths(config))[1:]))
    how = data.draw(st.sampled_from(["remove", "list", "mapping"]))
    value = _get(config, path)
    if how == "remove":
        parent = _get(config, path[:-1])
        parent.pop(path[-1])
    else:
        _set(config, path, [value] if how == "list" else {"value": value})
    load(config)


@pytest.mark.parametrize(
    "data, key",
    [
        ({1: 2, "name": "x"}, "1"),  # a YAML number as a key, beside text keys
        ({"controller": {None: 1}}, "controller.None"),
        ({"controller": {"nmpc": {True: 1}}}, "controller.nmpc.True"),
        ({"faults": [{"actuator": 0, "gain": 0.5, "start_time": 1.0, 2: 3}]}, "faults[0]"),
    ],
)
def test_keys_that_are_not_text_are_named(data, key):
    result = load(data)
    assert isinstance(result, ConfigError) and str(result).startswith(key)
