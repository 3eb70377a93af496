import copy
import random
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox.campaign.spec import load_sweep, normalized, run_id, set_path
from toolbox.config_loader import ConfigError

VARIANTS = {"nominal": {}, "adaptive": {"controller.wrappers": [{"type": "adaptive"}]}}


def test_grid_is_the_cartesian_product_under_every_variant(tiny_sweep):
    path = tiny_sweep(
        {
            "set": {"duration": 0.6},
            "grid": {"faults.0.gain": [0.3, 0.6, 0.9], "faults.0.start_time": [0.1, 0.2]},
            "variants": VARIANTS,
        }
    )
    sweep = load_sweep(path)
    assert len(sweep.runs) == 3 * 2 * 2
    scenarios = {tuple(r.scenario.values()) for r in sweep.runs}
    assert scenarios == {(g, t) for g in (0.3, 0.6, 0.9) for t in (0.1, 0.2)}
    for run in sweep.runs:
        assert run.config["duration"] == 0.6
        assert run.config["faults"][0]["gain"] == run.scenario["faults.0.gain"]
        assert run.config["faults"][0]["start_time"] == run.scenario["faults.0.start_time"]
        wrappers = run.config["controller"]["wrappers"]
        assert [w["type"] for w in wrappers] == ([] if run.variant == "nominal" else ["adaptive"])
        assert run.config["name"] == f"tiny_{run.variant}"
    assert sweep.variants == ("nominal", "adaptive")
    assert sweep.save == "metrics"


def test_random_scenarios_are_seeded_and_in_range(tiny_sweep):
    spec = {
        "random": {
            "n": 25,
            "seed": 3,
            "uniform": {"faults.0.gain": [0.2, 0.9]},
            "choice": {"faults.0.actuator": [0, 1]},
        }
    }
    first = load_sweep(tiny_sweep(spec))
    again = load_sweep(tiny_sweep(spec))
    assert [r.scenario for r in first.runs] == [r.scenario for r in again.runs]
    gains = [r.scenario["faults.0.gain"] for r in first.runs]
    assert len(first.runs) == 25 and all(0.2 <= g <= 0.9 for g in gains)
    assert {r.scenario["faults.0.actuator"] for r in first.runs} == {0, 1}
    spec["random"]["seed"] = 4
    other = load_sweep(tiny_sweep(spec))
    assert [r.scenario for r in other.runs] != [r.scenario for r in first.runs]


def test_random_beside_grid_adds_scenarios(tiny_sweep):
    spec = {
        "grid": {"faults.0.gain": [0.3, 0.6]},
        "random": {"n": 3, "seed": 1, "uniform": {"faults.0.gain": [0.2, 0.9]}},
    }
    assert len(load_sweep(tiny_sweep(spec)).runs) == 5


def test_swept_key_refines_the_variant(tiny_sweep):
    sweep = load_sweep(
        tiny_sweep(
            {
                "grid": {"controller.wrappers.0.n_samples": [5, 10]},
                "variants": {"adaptive": {"controller.wrappers": [{"type": "adaptive"}]}},
            }
        )
    )
    assert [r.config["controller"]["wrappers"][0]["n_samples"] for r in sweep.runs] == [5, 10]


def test_run_ids_are_stable_distinct_and_depend_on_the_version(tiny_sweep):
    path = tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.6]}, "variants": VARIANTS})
    ids = [r.run_id for r in load_sweep(path).runs]
    assert ids == [r.run_id for r in load_sweep(path).runs]
    assert len(set(ids)) == 4 and all(len(i) == 16 for i in ids)
    assert [r.run_id for r in load_sweep(path, version="9.9").runs] != ids
    config = load_sweep(path).runs[0].config
    reordered = dict(reversed(list(config.items())))
    assert run_id(reordered) == run_id(config)


def test_identical_runs_are_kept_once(tiny_sweep):
    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.5, 0.5, 0.7]}}))
    assert len(sweep.runs) == 2


def test_bad_key_names_the_run_and_the_key(tiny_sweep):
    path = tiny_sweep({"grid": {"faults.0.gian": [0.3]}, "variants": VARIANTS})
    with pytest.raises(ConfigError) as info:
        load_sweep(path)
    text = str(info.value)
    assert info.value.path == "faults[0].gian"
    assert "unknown key" in text and "variant 'nominal'" in text and "faults.0.gian=0.3" in text


def test_bad_value_names_the_run_and_the_key(tiny_sweep):
    path = tiny_sweep(
        {
            "grid": {"faults.0.gain": [0.5, -1.0]},
            "variants": {"nominal": {}, "bad": {"controller.nmpc.horizon": 1}},
        }
    )
    with pytest.raises(ConfigError) as info:
        load_sweep(path)
    assert info.value.path.startswith("controller.nmpc")
    assert "variant 'bad'" in str(info.value) and "faults.0.gain=0.5" in str(info.value)


@pytest.mark.parametrize(
    ("sweep", "key"),
    [
        ({"grid": {"faults.4.gain": [0.3]}}, "faults.4.gain"),
        ({"grid": {"duration.x": [1]}}, "duration.x"),
        ({"grid": {"faults.x": [1]}}, "faults.x"),
        ({"set": {"faults.4.gain": 0.3}}, "set.faults.4.gain"),
        ({"variants": {"v": {"controller.nmpc.horizon": "long"}}}, "controller.nmpc.horizon"),
        ({"grid": {"faults.0.gain": []}}, "grid.faults.0.gain"),
        ({"save": "everything"}, "save"),
        ({"seeds": 3}, "seeds"),
        ({"random": {"n": 0, "uniform": {"duration": [1, 2]}}}, "random.n"),
        ({"random": {"n": 2, "uniform": {"duration": [2, 1]}}}, "random.uniform.duration"),
    ],
)
def test_invalid_sweeps_name_the_key(tiny_sweep, sweep, key):
    with pytest.raises(ConfigError) as info:
        load_sweep(tiny_sweep(sweep))
    assert info.value.path == key, str(info.value)


def test_set_path_indexes_lists_and_creates_mappings():
    data = {"faults": [{"gain": 0.5}], "controller": {}}
    set_path(data, "faults.0.gain", 0.7)
    set_path(data, "controller.bobyqa.maxeval", 10)
    assert data == {"faults": [{"gain": 0.7}], "controller": {"bobyqa": {"maxeval": 10}}}


def test_a_bad_sweep_writes_nothing(tiny_sweep, tmp_path):
    import argparse

    from toolbox import sweep as command

    parser = argparse.ArgumentParser()
    command.add_subcommands(parser.add_subparsers())
    out = tmp_path / "out"
    path = tiny_sweep({"grid": {"faults.0.gian": [0.3]}})
    args = parser.parse_args(["sweep", str(path), "--out", str(out), "--workers", "1"])
    with pytest.raises(ConfigError):
        args.func(args)
    assert not out.exists()


def test_a_run_id_hashes_the_normalized_config_not_its_dump(tiny_sweep):
    config = load_sweep(tiny_sweep({"variants": VARIANTS})).runs[0].config
    with_default = copy.deepcopy(config)
    with_default["controller"]["bobyqa"] = {"max_evals": 400}  # the default, spelled out
    with_default["a_setting_added_later"] = None  # a new key at its (absent) default
    assert normalized(with_default) == {**normalized(config), "a_setting_added_later": None}
    assert run_id(with_default) != run_id(config)  # a key the defaults do not have counts
    del with_default["a_setting_added_later"]
    assert run_id(with_default) == run_id(config)
    changed = copy.deepcopy(config)
    changed["controller"]["nmpc"]["horizon"] = config["controller"]["nmpc"]["horizon"] + 1
    assert run_id(changed) != run_id(config)
    assert "controller" in normalized(changed) and "plant" not in normalized(config)


def _shuffled(data, rng):
    """``data`` with the keys of every mapping (nested too) in a random order."""
    if isinstance(data, dict):
        keys = list(data)
        rng.shuffle(keys)
        return {k: _shuffled(data[k], rng) for k in keys}
    if isinstance(data, list):
        return [_shuffled(x, rng) for x in data]
    return data


json_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=5),
)  # fmt: skip
json_data = st.recursive(
    json_leaf,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=5)
    ),
    max_leaves=12,
)


@settings(max_examples=50, deadline=None)
@given(config=st.dictionaries(st.text(max_size=8), json_data, max_size=6), seed=st.integers(0, 99))
def test_the_run_id_does_not_depend_on_key_order(config, seed):
    shuffled = _shuffled(config, random.Random(seed))
    assert run_id(shuffled, "1.0") == run_id(config, "1.0")
    assert run_id(config, "1.0") != run_id(config, "1.1")  # the version is part of it


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).parents[2] / "examples" / "sweeps").glob("*.yaml")),
    ids=lambda p: p.name,
)
def test_every_example_sweep_loads_and_validates_its_runs(path):
    """Each shipped sweep's runs are valid configs (load_sweep validates every one)."""
    from importlib import metadata

    base = path.parent / yaml.safe_load(path.read_text())["base"]
    if "robot:" in base.read_text():  # an arm of example-robot-data: the robots extra
        try:
            metadata.distribution("example-robot-data")
        except metadata.PackageNotFoundError:
            pytest.skip("example-robot-data is not installed (the robots extra)")
    sweep = load_sweep(path)
    assert sweep.runs and len({r.run_id for r in sweep.runs}) == len(sweep.runs)
