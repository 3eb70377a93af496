"""tools/mutation.py: the fixed random sample of a module's mutants and its score's interval."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def tool(tmp_path, monkeypatch):
    """tools/mutation.py with its mutants/ and equivalent list in tmp_path."""
    spec = importlib.util.spec_from_file_location("mutation", ROOT / "tools" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "MUTANTS", tmp_path / "mutants")
    monkeypatch.setattr(module, "EQUIVALENT", tmp_path / "equivalent.txt")
    return module


def store(tool, module, codes):
    """Write mutmut's meta file of ``module`` with these exit codes by mutant name."""
    meta = tool.MUTANTS / (tool.MODULES[module] + ".meta")
    meta.parent.mkdir(parents=True, exist_ok=True)
    meta.write_text(json.dumps({"exit_code_by_key": codes}))


def names(tool, module, n):
    return [f"{tool.prefix(module)}x_f__mutmut_{i}" for i in range(1, n + 1)]


def test_a_sample_is_fixed_by_the_module_and_a_larger_one_extends_it(tool):
    store(tool, "nmpc", dict.fromkeys(names(tool, "nmpc", 300)))
    stored = tool.results("nmpc")
    small, large = tool.sample("nmpc", stored, 50), tool.sample("nmpc", stored, 120)
    assert len(small) == 50 and len(large) == 120
    assert small == tool.sample("nmpc", stored, 50)  # the same on every call
    assert set(small) < set(large)
    assert small != sorted(names(tool, "nmpc", 300))[:50]  # shuffled, not the first names
    assert (
        tool.sample("nmpc", stored, None)
        == tool.sample("nmpc", stored, 300)
        == sorted(names(tool, "nmpc", 300))
    )


def test_the_score_of_a_sample_counts_only_its_mutants_and_gives_an_interval(tool):
    every = names(tool, "nmpc", 200)
    store(tool, "nmpc", dict.fromkeys(every))
    picked = set(tool.sample("nmpc", every, 40))
    # every sampled mutant killed but one, every other one survived
    codes = {k: (1 if k in picked else 0) for k in every}
    survivor = sorted(picked)[0]
    codes[survivor] = 0
    store(tool, "nmpc", codes)
    s = tool.score("nmpc", 40)
    assert (s["mutants"], s["sampled"], s["killed"]) == (200, 40, 39)
    assert s["survived"] == [survivor]
    assert s["score"] == pytest.approx(39 / 40)
    low, high = s["interval"]
    assert low < 39 / 40 < high <= 1
    whole = tool.score("nmpc")
    assert whole["sampled"] is None and whole["interval"] is None
    assert whole["killed"] == 39 and len(whole["survived"]) == 161


def test_the_wilson_interval_matches_its_formula_and_narrows_with_the_sample(tool):
    # 45 of 50: p = 0.9, z = 1.96 -> (0.7864, 0.9565) (Wilson 1927; Newcombe 1998, table I)
    low, high = tool.wilson(45, 50)
    assert (low, high) == pytest.approx((0.7864, 0.9565), abs=1e-4)
    low2, high2 = tool.wilson(450, 500)
    assert high2 - low2 < high - low
    assert tool.wilson(10, 10)[1] == pytest.approx(1.0)


def test_a_sample_needs_a_positive_size(tool, capsys):
    with pytest.raises(SystemExit):
        tool.main(["--sample", "0", "nmpc"])
    assert "--sample must be a positive number" in capsys.readouterr().err


def test_the_mutants_to_test_are_the_untested_and_surviving_ones_but_not_the_equivalent(tool):
    a, b, c, d, e = names(tool, "ftc", 5)
    store(tool, "ftc", {a: None, b: 0, c: 1, d: 0, e: 33})
    tool.EQUIVALENT.write_text(f"{d}  # a label\n")
    assert sorted(tool.to_test("ftc", tool.results("ftc"))) == sorted([a, b, e])
    assert tool.score("ftc")["equivalent"] == 1


@pytest.mark.parametrize("name", ["nmpc:0", "nmpc:x", "nmpc:-3"])
def test_a_sample_size_after_a_module_must_be_a_positive_number(tool, capsys, name):
    with pytest.raises(SystemExit):
        tool.main(["--report", name])
    assert (
        f"{name}: the sample after the colon must be a positive number" in capsys.readouterr().err
    )
