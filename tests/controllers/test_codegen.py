import logging

import numpy as np
import pytest

from toolbox.controllers import NMPC, Bobyqa, BobyqaSettings, NMPCSettings, codegen

needs_compiler = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@pytest.fixture
def compiling(monkeypatch, tmp_path):
    """Compilation on, into a fresh cache folder."""
    monkeypatch.setenv("FTNMPC_COMPILE", "1")
    monkeypatch.setenv("FTNMPC_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def small_cost(toy_predictor):
    s = NMPCSettings(
        horizon=4,
        control_horizon=2,
        torque_min=(-5.0, -5.0),
        torque_max=(5.0, 5.0),
        move_max=(3.0, 3.0),
    )
    return NMPC(toy_predictor, Bobyqa(BobyqaSettings(compile=False)), s).cost_function


@needs_compiler
def test_compiled_and_vm_agree(compiling, toy_predictor, rng):
    vm = small_cost(toy_predictor)
    compiled = codegen.compile_function(vm)
    assert compiled.is_a("External")
    for _ in range(20):
        z, p = rng.normal(size=vm.nnz_in(0)) * 4, rng.normal(size=vm.nnz_in(1))
        a, b = float(vm(z, p)), float(compiled(z, p))
        assert abs(a - b) <= 1e-12 * max(1.0, abs(a))


@needs_compiler
def test_cache_hit_reuses_the_library(compiling, toy_predictor, monkeypatch):
    vm = small_cost(toy_predictor)
    codegen.compile_function(vm)
    libraries = list(compiling.glob("*.so")) + list(compiling.glob("*.dll"))
    assert len(libraries) == 1
    mtime = libraries[0].stat().st_mtime_ns

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again despite the cache")

    monkeypatch.setattr(codegen.subprocess, "run", no_compiler)
    again = codegen.compile_function(vm)
    assert again.is_a("External")
    assert libraries[0].stat().st_mtime_ns == mtime
    assert codegen.library_path(vm) == libraries[0]


def test_no_compiler_falls_back_to_the_vm(compiling, toy_predictor, monkeypatch, caplog):
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    vm = small_cost(toy_predictor)
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        result = codegen.compile_function(vm)
    assert result is vm
    assert "no C compiler" in caplog.text
    # the optimizer still works on the VM
    nmpc = NMPC(
        toy_predictor, Bobyqa(), NMPCSettings(horizon=3, control_horizon=1, move_max=(20.0, 20.0))
    )
    nmpc.reset(np.zeros(4))
    u, solution = nmpc.step(np.zeros(4), np.full((4, 2), 0.1))
    assert np.all(np.isfinite(u)) and solution.n_evals > 0


def test_failing_compiler_falls_back_to_the_vm(compiling, toy_predictor, monkeypatch, caplog):
    class Done:
        returncode, stderr = 1, "error: broken compiler"

    monkeypatch.setattr(codegen.subprocess, "run", lambda *a, **k: Done())
    monkeypatch.setattr(codegen.shutil, "which", lambda name: "/usr/bin/" + name)
    vm = small_cost(toy_predictor)
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        assert codegen.compile_function(vm) is vm
    assert "broken compiler" in caplog.text


def test_disabled_by_environment(monkeypatch, toy_predictor):
    monkeypatch.setenv("FTNMPC_COMPILE", "0")
    vm = small_cost(toy_predictor)
    assert codegen.compile_function(vm) is vm


@needs_compiler
def test_bobyqa_uses_the_compiled_cost(compiling, toy_predictor):
    s = NMPCSettings(horizon=3, control_horizon=1, move_max=(20.0, 20.0))
    fast = NMPC(toy_predictor, Bobyqa(BobyqaSettings(compile=True)), s)
    slow = NMPC(toy_predictor, Bobyqa(BobyqaSettings(compile=False)), s)
    assert fast.build().solver_.function_.is_a("External")
    assert not slow.build().solver_.function_.is_a("External")
    x, ref = np.array([0.1, -0.1, 0.0, 0.2]), np.full((4, 2), 0.2)
    results = []
    for nmpc in (fast, slow):
        nmpc.reset(x)
        nmpc.observe(x)
        results.append(nmpc.solve(x, ref, np.ones(2)))
    # same arithmetic, same deterministic optimizer: the same answer
    np.testing.assert_allclose(results[0].plan, results[1].plan, atol=1e-9)
