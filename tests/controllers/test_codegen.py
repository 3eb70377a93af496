import logging
import os
import shutil
import subprocess
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers import NMPC, Bobyqa, BobyqaSettings, NMPCSettings, codegen

needs_compiler = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")
posix_only = pytest.mark.skipif(not hasattr(os, "getuid"), reason="file modes and owners: POSIX")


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
    inode = libraries[0].stat().st_ino  # a rebuild renames a new file into place

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again despite the cache")

    monkeypatch.setattr(codegen, "_run_compiler", no_compiler)
    again = codegen.compile_function(vm)
    assert again.is_a("External")
    assert libraries[0].stat().st_ino == inode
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
        returncode, stdout, stderr = 1, "", "error: broken compiler"

    monkeypatch.setattr(codegen, "_run_compiler", lambda *a, **k: Done())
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


# --- the cache looks after itself (issue 11, item 2) ---


def tiny(scale=1.0):
    """A two-input function that compiles in a fraction of a second; ``scale`` changes its code."""
    x = ca.SX.sym("x", 2)
    return ca.Function("tiny", [x], [scale * ca.sin(x[0]) * x[1] + x[0]])


def agrees(compiled, function):
    for z in ([0.3, -1.2], [2.0, 0.5]):
        assert abs(float(compiled(z)) - float(function(z))) <= 1e-12


def count_builds(monkeypatch):
    """Wrap the compiler runs (not ``--version``) to count them."""
    builds = []
    real_run = codegen._run_compiler

    def run(command):
        builds.append(command)
        return real_run(command)

    monkeypatch.setattr(codegen, "_run_compiler", run)
    return builds


def plant(path, content):
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    path.write_bytes(content)


@needs_compiler
def test_a_corrupt_cached_library_is_removed_and_rebuilt(compiling, caplog):
    f = tiny()
    library = codegen.library_path(f)
    plant(library, b"\x7fELF truncated by a full disk")
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        compiled = codegen.compile_function(f)
    assert compiled.is_a("External")
    agrees(compiled, f)
    assert "does not load" in caplog.text and "file too short" in caplog.text
    assert library.stat().st_size > 1000
    # the next process finds a good library
    assert codegen.compile_function(f).is_a("External")


@needs_compiler
def test_a_library_that_keeps_failing_to_load_is_rebuilt_only_once(compiling, monkeypatch, caplog):
    def broken_loader(name, path, options):
        raise RuntimeError(f"Cannot load\n  Error code: {path}: wrong ELF class: ELFCLASS32")

    builds = count_builds(monkeypatch)
    monkeypatch.setattr(codegen.ca, "external", broken_loader)
    cached = tiny()
    plant(codegen.library_path(cached), b"built on another machine")
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        assert codegen.compile_function(cached) is cached
    assert len(builds) == 1
    assert "does not load" in caplog.text and "virtual machine" in caplog.text
    assert "wrong ELF class" in caplog.text
    # a library that fails right after its own build is not built again
    fresh = tiny(scale=3.0)
    assert codegen.compile_function(fresh) is fresh
    assert len(builds) == 2


def test_the_cache_key_includes_compiler_version_and_platform(compiling, monkeypatch):
    f = tiny()
    base = codegen.library_path(f)
    assert codegen.library_path(f) == base
    with monkeypatch.context() as m:
        m.setattr(codegen, "_compiler_version", lambda compiler: "gcc (Other) 99.1.0")
        assert codegen.library_path(f) != base
    with monkeypatch.context() as m:
        m.setattr(codegen.platform, "machine", lambda: "riscv64")
        assert codegen.library_path(f) != base
    with monkeypatch.context() as m:
        m.setattr(codegen.sys, "platform", "freebsd14")
        assert codegen.library_path(f) != base
    assert codegen.library_path(f) == base


@needs_compiler
def test_the_compiler_version_is_asked_once_per_process(monkeypatch):
    compiler = codegen.find_compiler()
    expected = subprocess.run([compiler, "--version"], capture_output=True, text=True).stdout
    codegen._compiler_version.cache_clear()
    asked = []
    real_run = subprocess.run

    def run(command, *args, **kwargs):
        asked.append(command)
        return real_run(command, *args, **kwargs)

    monkeypatch.setattr(codegen.subprocess, "run", run)
    try:
        assert codegen._compiler_version(compiler) == expected.splitlines()[0].strip()
        assert codegen._compiler_version(compiler) == expected.splitlines()[0].strip()
        assert asked == [[compiler, "--version"]]
        assert codegen._compiler_version("/nonexistent/cc") == "unknown"
    finally:
        codegen._compiler_version.cache_clear()


@needs_compiler
def test_leftover_build_folders_are_removed_but_not_a_running_build(compiling):
    now = time.time()
    killed, running = compiling / ".build-killed", compiling / ".build-running"
    for folder, age_s in ((killed, 3600.0), (running, 60.0)):
        folder.mkdir(parents=True)
        (folder / "half.c").write_text("int x;")
        os.utime(folder, (now - age_s, now - age_s))
    assert codegen.compile_function(tiny()).is_a("External")
    assert not killed.exists()
    assert (running / "half.c").is_file()


@needs_compiler
def test_least_recently_used_libraries_are_evicted_down_to_the_bound(compiling, monkeypatch):
    monkeypatch.setenv("FTNMPC_CACHE_MAX_MB", "0.25")
    compiling.mkdir(mode=0o700)
    now = time.time()
    fakes = [compiling / f"{i:032x}.so" for i in range(4)]  # oldest first
    for age_h, fake in zip((4, 3, 2, 1), fakes):
        fake.write_bytes(b"\0" * 100_000)
        os.utime(fake, (now - 3600 * age_h,) * 2)
    foreign = compiling / "not-ours.so"
    foreign.write_bytes(b"\0" * 300_000)
    os.utime(foreign, (now - 86400,) * 2)
    f = tiny()
    assert codegen.compile_function(f).is_a("External")
    new = codegen.library_path(f)
    assert new.stat().st_size < 50_000
    # new + two newest = at most 250 kB; one more would be over
    assert [fake.exists() for fake in fakes] == [False, False, True, True]
    assert new.is_file() and foreign.is_file()
    # eviction runs once per process: the next build leaves the cache as it is
    fakes[0].write_bytes(b"\0" * 100_000)
    assert codegen.compile_function(tiny(scale=2.0)).is_a("External")
    assert fakes[0].is_file()


@needs_compiler
def test_a_cache_hit_marks_the_library_as_recently_used(compiling):
    f = tiny()
    codegen.compile_function(f)
    library = codegen.library_path(f)
    old = time.time() - 86400
    os.utime(library, (old, old))
    inode = library.stat().st_ino
    assert codegen.compile_function(f).is_a("External")
    assert library.stat().st_mtime > old + 3600
    assert library.stat().st_ino == inode  # loaded, not rebuilt


def test_a_bad_cache_bound_warns_and_uses_the_default(monkeypatch, caplog):
    monkeypatch.delenv("FTNMPC_CACHE_MAX_MB", raising=False)
    assert codegen._cache_limit_mb() == 500.0
    monkeypatch.setenv("FTNMPC_CACHE_MAX_MB", "12.5")
    assert codegen._cache_limit_mb() == 12.5
    for bad in ("lots", "-1", "nan"):
        monkeypatch.setenv("FTNMPC_CACHE_MAX_MB", bad)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
            assert codegen._cache_limit_mb() == 500.0
        assert f"FTNMPC_CACHE_MAX_MB='{bad}'" in caplog.text


def loaded_paths(monkeypatch):
    """Record the library paths that casadi.external loads."""
    paths = []
    real_external = ca.external

    def external(name, path, *args):
        paths.append(Path(path))
        return real_external(name, path, *args)

    monkeypatch.setattr(codegen.ca, "external", external)
    return paths


@needs_compiler
@posix_only
def test_a_library_planted_in_a_world_writable_cache_is_not_loaded(
    compiling, tmp_path, monkeypatch, caplog
):
    f, impostor = tiny(), tiny(scale=-7.0)  # same name and signature, other values
    forged = codegen.compile_function(impostor, directory=tmp_path / "attacker")
    compiling.mkdir()
    compiling.chmod(0o777)
    target = codegen.library_path(f)
    shutil.copyfile(codegen.library_path(impostor, directory=tmp_path / "attacker"), target)
    assert float(forged([0.3, -1.2])) != pytest.approx(float(f([0.3, -1.2])))
    paths = loaded_paths(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        compiled = codegen.compile_function(f)
    assert compiled.is_a("External")
    agrees(compiled, f)
    assert "writable by group or others (mode 0o777)" in caplog.text
    assert "chmod 700" in caplog.text
    assert paths and all(path.parent != compiling for path in paths)
    folder = paths[-1].parent.stat()
    assert folder.st_mode & 0o777 == 0o700 and folder.st_uid == os.getuid()
    assert sorted(p.name for p in compiling.iterdir()) == [target.name]  # nothing built there


@needs_compiler
@posix_only
def test_a_cache_folder_owned_by_another_user_is_not_loaded_from(compiling, monkeypatch, caplog):
    compiling.mkdir(mode=0o700)
    real_uid = os.getuid()
    monkeypatch.setattr(codegen.os, "getuid", lambda: real_uid + 1)
    paths = loaded_paths(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        assert codegen.compile_function(tiny()).is_a("External")
    assert f"owned by user id {real_uid}, not by this user ({real_uid + 1})" in caplog.text
    assert paths and all(path.parent != compiling for path in paths)
    assert list(compiling.iterdir()) == []


@needs_compiler
@posix_only
def test_a_new_cache_folder_is_private(compiling):
    assert not compiling.exists()
    assert codegen.compile_function(tiny()).is_a("External")
    assert compiling.stat().st_mode & 0o777 == 0o700


@needs_compiler
def test_compiles_are_recorded_and_a_large_function_gets_the_cheap_flags(
    compiling, monkeypatch, tmp_path
):
    x = ca.SX.sym("x", 3)
    small = ca.Function("small_f", [x], [ca.sin(x) * x])
    seen = []
    with codegen.recording(on_record=seen.append) as log:
        codegen.compile_function(small)
        codegen.compile_function(small)  # the second time from the cache
        monkeypatch.setattr(codegen, "LARGE_INSTRUCTIONS", small.n_instructions() - 1)
        codegen.compile_function(ca.Function("large_f", [x], [ca.cos(x) * x]))
    assert [r["outcome"] for r in log] == ["compiled", "cached", "compiled"]
    assert [r["flags"] for r in log] == ["-O1", "-O1", "-O0"]
    assert seen == log and all(r["seconds"] >= 0 for r in log)


def test_a_hot_large_function_gets_the_hot_flags_up_to_its_bound():
    fast, large, hot = ("-O2",), codegen.LARGE_INSTRUCTIONS + 1, codegen.HOT_INSTRUCTIONS
    assert codegen.flags_for(large - 1, fast) == fast
    assert codegen.flags_for(large - 1, fast, hot=True) == fast
    assert codegen.flags_for(large, fast) == codegen.LARGE_FLAGS
    assert codegen.flags_for(large, fast, hot=True) == codegen.HOT_FLAGS
    assert codegen.flags_for(hot, fast, hot=True) == codegen.HOT_FLAGS
    assert codegen.flags_for(hot + 1, fast, hot=True) == codegen.LARGE_FLAGS


@needs_compiler
def test_a_hot_function_is_compiled_with_the_hot_flags(compiling, monkeypatch):
    x = ca.SX.sym("x", 3)
    function = ca.Function("hot_f", [x], [ca.sin(x) * x])
    monkeypatch.setattr(codegen, "LARGE_INSTRUCTIONS", function.n_instructions() - 1)
    with codegen.recording() as log:
        compiled = codegen.compile_function(function, flags=codegen.FAST_FLAGS, hot=True)
    assert [r["flags"] for r in log] == [" ".join(codegen.HOT_FLAGS)]
    np.testing.assert_allclose(compiled([0.1, 0.2, 0.3]), function([0.1, 0.2, 0.3]), rtol=1e-15)


def test_the_largest_body_of_an_mx_function_is_the_largest_sx_function_it_calls():
    """An MX rollout that calls a large SX step N times is as large as that step for gcc."""
    x = ca.SX.sym("x", 3)
    step = ca.Function("step_f", [x], [ca.sin(x) * x + ca.cos(x) ** 2])
    small = ca.Function("small_f", [x], [x * 2])
    y = ca.MX.sym("y", 3)
    rollout = ca.Function("rollout_f", [y], [step(small(step(y)))])
    assert rollout.n_instructions() < step.n_instructions()
    assert codegen.largest_body(rollout) == step.n_instructions()
    assert codegen.largest_body(step) == step.n_instructions()


@needs_compiler
def test_toolbox_build_compiles_a_configs_functions_into_the_cache(compiling, tmp_path, capsys):
    import yaml

    from toolbox.cli import main

    path = tmp_path / "c.yaml"
    data = {"controller": {"optimizer": "bobyqa", "nmpc": {"horizon": 3, "control_horizon": 1}}}
    path.write_text(yaml.safe_dump(data))
    assert main(["build", str(path)]) == 0
    out = capsys.readouterr().out
    assert "nmpc_cost: compiled -O1" in out and "1 compiled" in out
    assert main(["build", str(path)]) == 0
    assert "nmpc_cost: cached" in capsys.readouterr().out
    assert any(compiling.glob("*.so"))


def running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (ended, not yet reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_a_compiler_past_its_timeout_is_ended_with_its_children(monkeypatch, tmp_path):
    marker = tmp_path / "child.pid"
    script = f"sleep 30 & echo $! > {marker}; wait"  # a driver with a child, as gcc and cc1
    monkeypatch.setattr(codegen, "_COMPILE_TIMEOUT_S", 1.0)
    start = time.perf_counter()
    with pytest.raises(subprocess.TimeoutExpired):
        codegen._run_compiler(["sh", "-c", script])
    assert time.perf_counter() - start < 10.0  # not held until the child's 30 s are up
    child = int(marker.read_text())
    time.sleep(0.2)
    assert not running(child)


def test_toolbox_build_reports_the_functions_the_stack_compiles_as_it_is_built(tmp_path, capsys):
    """The EKF compiles its step when the stack is built, before ``controller.build()``:
    ``toolbox build`` lists it too (here on the suite's VM: ``disabled``)."""
    import yaml

    from toolbox.cli import main

    path = tmp_path / "c.yaml"
    nmpc = {"horizon": 3, "control_horizon": 1, "offset": "disturbance_observer"}
    data = {"controller": {"optimizer": "rti", "nmpc": nmpc, "estimator": {"type": "ekf"}}}
    path.write_text(yaml.safe_dump(data))
    assert main(["build", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ekf_step: disabled" in out and "nmpc_gauss_newton: disabled" in out
    assert "3 functions in" in out
