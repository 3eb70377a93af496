"""Each optimizer's settings: every rule at its boundary, and the key and message of its error."""

import casadi as ca
import pytest

from toolbox.config import ConfigError
from toolbox.controllers.optimizers.bobyqa import BobyqaSettings
from toolbox.controllers.optimizers.fatrop import FatropSettings
from toolbox.controllers.optimizers.ipopt import IpoptSettings
from toolbox.controllers.optimizers.rti import DENSE_QP_SOLVERS, RtiSettings
from toolbox.controllers.optimizers.slack_qp import QP_SOLVERS
from toolbox.controllers.optimizers.sqp import SqpSettings

BAD = [  # settings class, the bad value, its key, the whole message
    (RtiSettings, {"formulation": "sparse"}, "formulation",
     "expected condensed or multiple_shooting, got 'sparse'"),
    (RtiSettings, {"qp_solver": "gurobi"}, "qp_solver",
     f"expected one of {', '.join(DENSE_QP_SOLVERS)}, got 'gurobi'"),
    (RtiSettings, {"max_iter": 0}, "max_iter", "must be >= 1, got 0"),
    (RtiSettings, {"xtol": 0.0}, "xtol", "must be > 0, got 0.0"),
    (SqpSettings, {"max_iter": 0}, "max_iter", "must be >= 1, got 0"),
    (SqpSettings, {"xtol": 0.0}, "xtol", "must be > 0, got 0.0"),
    (SqpSettings, {"ftol_rel": -1e-12}, "ftol_rel", "must be >= 0, got -1e-12"),
    (SqpSettings, {"model_tol": -1e-12}, "model_tol", "must be >= 0, got -1e-12"),
    (SqpSettings, {"qp_solver": "gurobi"}, "qp_solver",
     f"expected auto or one of {', '.join(QP_SOLVERS)}, got 'gurobi'"),
    (FatropSettings, {"max_iter": 0}, "max_iter", "must be >= 1, got 0"),
    (FatropSettings, {"tol": 0.0}, "tol", "must be > 0, got 0.0"),
    (FatropSettings, {"structure_detection": "x"}, "structure_detection",
     "expected manual or auto, got 'x'"),
    (IpoptSettings, {"max_iter": 0}, "max_iter", "must be >= 1, got 0"),
    (IpoptSettings, {"tol": 0.0}, "tol", "must be > 0, got 0.0"),
    (BobyqaSettings, {"xtol_rel": -1e-12}, "xtol_rel", "must be >= 0, got -1e-12"),
    (BobyqaSettings, {"ftol_rel": -1e-12}, "ftol_rel", "must be >= 0, got -1e-12"),
    (BobyqaSettings, {"xtol_abs": -1e-12}, "xtol_abs", "must be >= 0, got -1e-12"),
    (BobyqaSettings, {"initial_step": -1e-12}, "initial_step", "must be >= 0, got -1e-12"),
    (BobyqaSettings, {"step_floor": -1e-12}, "step_floor", "must be >= 0, got -1e-12"),
    (BobyqaSettings, {"max_evals": 0}, "max_evals", "must be >= 1, got 0"),
    (BobyqaSettings, {"step_floor": 0.31}, "step_floor",
     "needs 0 < step_floor <= initial_step, got 0.31 and initial_step 0.3"),
]  # fmt: skip

GOOD = [  # each rule's boundary value that passes
    (RtiSettings, {"formulation": "multiple_shooting", "max_iter": 1, "xtol": 1e-300}),
    (RtiSettings, {"qp_solver": "qrqp"}),
    (SqpSettings, {"max_iter": 1, "xtol": 1e-300, "ftol_rel": 0.0, "model_tol": 0.0}),
    (SqpSettings, {"qp_solver": "auto"}),
    (SqpSettings, {"qp_solver": QP_SOLVERS[-1]}),
    (FatropSettings, {"max_iter": 1, "tol": 1e-300, "structure_detection": "auto"}),
    (IpoptSettings, {"max_iter": 1, "tol": 1e-300}),
    (BobyqaSettings, {k: 0.0 for k in ("xtol_rel", "ftol_rel", "xtol_abs", "initial_step")}),
    (BobyqaSettings, {"max_evals": 1, "step_floor": 0.3, "initial_step": 0.3}),
]


@pytest.mark.parametrize("settings, values, key, message", BAD)
def test_a_bad_setting_names_its_key_and_says_what_was_wrong(settings, values, key, message):
    with pytest.raises(ConfigError) as error:
        settings(**values)
    assert (error.value.path, error.value.message) == (key, message)


@pytest.mark.parametrize("settings, values", GOOD)
def test_each_rule_accepts_its_boundary(settings, values):
    made = settings(**values)
    assert all(getattr(made, k) == v for k, v in values.items())


@pytest.mark.parametrize(
    "values, plugin, key",
    [({}, "daqp", "qp_solver"), ({"formulation": "multiple_shooting"}, "hpipm", "formulation")],
)
def test_rti_names_the_qp_plugin_this_casadi_build_lacks(monkeypatch, values, plugin, key):
    asked = []
    monkeypatch.setattr(ca, "has_conic", lambda name: asked.append(name) and False)
    with pytest.raises(ConfigError) as error:
        RtiSettings(**values)
    assert asked == [plugin]
    assert (error.value.path, error.value.message) == (
        key,
        f"this casadi build ({ca.__version__}) has no {plugin} QP plugin",
    )


def test_fatrop_says_when_this_casadi_build_lacks_it(monkeypatch):
    asked = []
    monkeypatch.setattr(ca, "has_nlpsol", lambda name: asked.append(name) and False)
    with pytest.raises(ConfigError) as error:
        FatropSettings()
    assert asked == ["fatrop"]
    assert (error.value.path, error.value.message) == (
        "structure_detection",
        f"this casadi build ({ca.__version__}) has no fatrop plugin",
    )
