"""docs/architecture.md is true: its layer table matches the import graph, its registry
table the registry, its file listings the files, and its examples run.

The ``python`` blocks are executed in order in one namespace from the repository
root (once per module; the registrations are undone afterwards), then each example
component is checked on its own and in the closed loop the last block runs.
"""

from __future__ import annotations

import configparser
import os
import re
import sys
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from test_architecture import import_graph

from toolbox import registry
from toolbox.controllers.optimizers import Problem

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs/architecture.md"
FENCE = re.compile(r"^( *)```(\w+)([^\n]*)\n(.*?)^\1```", re.S | re.M)


@pytest.fixture(scope="module", autouse=True)
def registry_restored():
    """Undo this module's registrations afterwards: other tests list the registered names."""
    with registry.scoped():
        yield


def blocks(language: str) -> list[tuple[str, str]]:
    """``(info, code)`` of the doc's fenced blocks in ``language``, indentation removed."""
    found = []
    for indent, lang, info, body in FENCE.findall(DOC.read_text()):
        if lang == language:
            lines = body.splitlines(keepends=True)
            found.append((info.strip(), "".join(line[len(indent) :] for line in lines)))
    return found


def floors() -> list[tuple[str, list[str]]]:
    """The layer table, top floor first: (floor name, module prefixes)."""
    (table,) = [code for info, code in blocks("text") if info == "floors"]
    rows = []
    for line in table.splitlines():
        name, modules = re.match(r"(\S+(?: \S+)*?) {2,}(.*)", line).groups()
        rows.append((name, modules.split()))
    return rows


def floor_of(module: str, table: list[tuple[str, list[str]]]) -> int:
    """Height of ``module`` (0: ground); its longest matching prefix in the table decides.

    ``toolbox`` names the package's ``__init__`` alone.
    """
    best, height = -1, None
    for i, (_, prefixes) in enumerate(table):
        for prefix in prefixes:
            full = "toolbox" if prefix == "toolbox" else f"toolbox.{prefix}"
            inside = module == full or (prefix != "toolbox" and module.startswith(full + "."))
            if inside and len(full) > best:
                best, height = len(full), len(table) - 1 - i
    if height is None:
        raise AssertionError(f"{module} is on no floor of docs/architecture.md; add it there")
    return height


# -- the layer table and the registry table ----------------------------------------------
def test_floor_parser_reads_the_table():
    table = floors()
    assert [name for name, _ in table][0] == "commands" and table[-1][0] == "ground"
    assert floor_of("toolbox.controllers.optimizers.sqp", table) == floor_of(
        "toolbox.controllers", table
    )
    assert floor_of("toolbox.training.cli", table) > floor_of("toolbox.training.data", table)


def test_every_import_goes_to_the_same_floor_or_below():
    table = floors()
    upward = [
        f"{module} ({table[-1 - floor_of(module, table)][0]}) imports {target} "
        f"({table[-1 - floor_of(target, table)][0]})"
        for module, targets in sorted(import_graph().items())
        for target in sorted(targets)
        if floor_of(target, table) > floor_of(module, table)
    ]
    assert not upward, "imports that go up a floor:\n" + "\n".join(upward)


def test_the_registry_table_names_every_role_group_and_what_build_reads():
    text = DOC.read_text()
    rows = {m[0]: m for m in re.findall(r"^\| (\w+) \| (.*?) \| `(.*?)` \| (.*?) \|$", text, re.M)}
    assert set(rows) == set(registry.ROLES)
    groups = configparser.ConfigParser()
    groups.read(ROOT / "setup.cfg")
    declared = {k for k in groups["options.entry_points"] if k.startswith("ftnmpc.")}
    assert {row[2] for row in rows.values()} == {f"ftnmpc.{role}" for role in registry.ROLES}
    assert declared <= {row[2] for row in rows.values()}
    docstring = " ".join(registry.__doc__.split())
    for role, (_, _, _, reads) in rows.items():
        names = re.findall(r"`(ctx\.\w+)`", reads)
        line = re.search(rf"\* ``{role}``: (.*?)(\* ``|$)", docstring)
        assert line or not names, role
        for name in names:  # what the registry's docstring says
            assert f"``{name}``" in line.group(1), (role, name)


def test_blocks_that_show_a_file_are_that_file():
    shown = [(info, code) for lang in ("python", "yaml") for info, code in blocks(lang)]
    files = [(info.split("=", 1)[1], code) for info, code in shown if info.startswith("file=")]
    assert {path for path, _ in files} >= {
        "examples/plugins/pendulum.py",
        "examples/configs/pendulum_nominal.yaml",
    }
    for path, code in files:
        assert code == (ROOT / path).read_text(), f"docs/architecture.md shows an old {path}"


def test_the_layer_figure_is_in_place():
    assert (ROOT / "docs/figures/architecture/layers.png").stat().st_size > 10_000


# -- the examples ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def doc():
    """Namespace after running every python block of the doc, in order, from the root."""
    module = types.ModuleType("architecture_doc")  # dataclasses look their module up
    sys.modules[module.__name__] = module
    namespace = module.__dict__
    here = os.getcwd()
    os.chdir(ROOT)
    try:
        for i, (info, code) in enumerate(blocks("python")):
            if not info.startswith("file="):
                exec(compile(code, f"docs/architecture.md[python block {i}]", "exec"), namespace)
    finally:
        os.chdir(here)
    return namespace


def test_the_examples_are_registered_under_their_names(doc):
    assert registry.get("predictors", "euler") is doc["EulerSettings"]
    assert registry.get("optimizers", "projected_gradient") is doc["ProjectedGradientSettings"]
    assert registry.get("wrappers", "clip") is doc["ClipSettings"]
    assert "damped_pendulum" in registry.names("plants")


def test_euler_predictor_converges_to_the_plants_own_step(doc):
    settings = registry.get("plants", "damped_pendulum")()
    plant = settings.build(registry.BuildContext(dt=0.02, n_substeps=20))
    x, u, p = np.array([0.4, -1.0]), np.array([2.0]), np.array([0.5])
    exact = np.asarray(plant.step_function(x, u, p)).ravel()  # RK4, 20 sub-steps
    errors = [
        np.abs(doc["EulerPredictor"](plant, n).step(x, u, p) - exact).max() for n in (1, 2, 4)
    ]
    assert errors[0] > 1.8 * errors[1] > 1.8**2 * errors[2] > 0  # first order in h
    predictor = doc["EulerSettings"](n_steps=3).build(registry.BuildContext(plant=plant))
    symbolic = predictor.function(x, u, p)  # the Function the NMPC rolls out
    assert np.asarray(symbolic).ravel() == pytest.approx(predictor.step(x, u, p), abs=1e-14)


def test_projected_gradient_finds_the_bounded_minimum_of_a_quadratic(doc):
    z, p = ca.SX.sym("z", 3), ca.SX.sym("P", 3)
    cost = ca.Function("J", [z, p], [ca.sumsqr(z - p) + 0.5 * (z[0] - z[1]) ** 2])
    problem = Problem(cost, lower=-np.ones(3), upper=np.ones(3))
    optimizer = doc["ProjectedGradient"](doc["ProjectedGradientSettings"](max_iter=200))
    first, second = optimizer.setup(problem), optimizer.setup(problem)
    assert first is not second and optimizer.settings.max_iter == 200  # unchanged by setup
    result = first.solve(np.array([3.0, 0.2, -0.4]), np.zeros(3))
    # z2 = -0.4 (free); z0 at its bound 1; z1 minimizes (z1 - 0.2)^2 + 0.5 (1 - z1)^2
    assert result.success and result.z == pytest.approx([1.0, 0.4666667, -0.4], abs=1e-3)
    assert np.all(result.z <= 1.0) and result.n_evals >= 2


def test_clip_wrapper_keeps_solve_pure_and_counts_on_commit(doc):
    from toolbox.controllers.base import Controller, Solution

    class Constant(Controller):
        def reset(self, x0, u0=None):
            pass

        def solve(self, x, ref, params, warm_plan=None, deadline=None):
            return Solution(u=np.array([8.0, -1.0]), params=params)

        def model_params(self):
            return np.ones(2)

    clip = registry.get("wrappers", "clip")(limit=3.0)
    controller = clip.build(registry.BuildContext(inner=Constant()))
    controller.reset(np.zeros(2))
    first = controller.solve(np.zeros(2), np.zeros((1, 1)), np.ones(2))
    again = controller.solve(np.zeros(2), np.zeros((1, 1)), np.ones(2))
    assert controller.n_clipped == 0 and first.u.tolist() == again.u.tolist() == [3.0, -1.0]
    assert controller.commit(first).tolist() == [3.0, -1.0] and controller.n_clipped == 1
    assert repr(controller).startswith("Clip<")


def test_the_closed_loop_uses_all_four_and_tracks(doc):
    result, config = doc["result"], doc["config"]
    assert result.facts.controller == "Clip<NMPC(EulerPredictor, projected_gradient)>"
    assert config.plant.type == "damped_pendulum" and result.facts.labels["outputs"] == ["th"]
    assert np.abs(result.inputs).max() <= 4.0  # the wrapper's limit, below the plant's 10 N m
    clipped = result.stats["n_clipped"]
    assert np.all(np.diff(clipped) >= 0) and 0 < clipped[-1] < len(result.inputs)
    assert set(result.metrics()["chi"]) == {"th"} and len(result.metrics()["chi"]["th"]) == 2
    # the first step (30 deg) is reached before the preview of the second starts (0.6 s - N dt)
    assert abs(np.rad2deg(result.outputs[20, 0]) - 30.0) < 2.0
    assert abs(np.rad2deg(result.outputs[-1, 0]) - 10.0) < 2.0


def test_the_docs_error_message_for_a_misspelled_name_is_the_real_one(doc):
    from toolbox.config import ExperimentConfig
    from toolbox.config_loader import ConfigError

    with pytest.raises(ConfigError) as info:
        ExperimentConfig.from_dict({"controller": {"optimizer": "projected_gradiant"}})
    message = str(info.value)
    assert message.startswith("controller.optimizer: unknown optimizer 'projected_gradiant'")
    assert " ".join(message.split()) in " ".join(DOC.read_text().replace("`", "").split())


def test_the_fault_example_adds_its_torque_on_the_plant(doc):
    assert registry.get("faults", "oscillation") is doc["Oscillation"]
    shaken = doc["shaken"]
    assert isinstance(shaken.faults[0], doc["Oscillation"])
    plant = shaken.plant.params.build(
        registry.BuildContext(dt=0.02, faults=shaken.faults, n_substeps=4)
    )
    calm = shaken.plant.params.build(registry.BuildContext(dt=0.02, n_substeps=4))
    x0 = np.array([0.0, 0.0])
    plant.reset(x0), calm.reset(x0)
    for _ in range(12):  # a quarter period: the added torque pushes one way
        shaken_x, calm_x = plant.step(np.zeros(1)), calm.step(np.zeros(1))
    assert calm_x.tolist() == [0.0, 0.0] and shaken_x[0] > 1e-4
