"""SoftInequalities: what it accepts, its penalty and its slacks' cost."""

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers.optimizers import SoftInequalities

Z, P = ca.SX.sym("z", 2), ca.SX.sym("P", 1)
G = ca.Function("g", [Z, P], [ca.vertcat(Z[0] - P, -Z[1])])


def test_the_slacks_cost_l1_sum_plus_l2_sum_of_squares():
    soft = SoftInequalities(G, 3.0, 0.5)
    slacks = np.array([0.2, 1.5])
    assert float(soft.slack_cost(ca.DM(slacks))) == pytest.approx(3.0 * 1.7 + 0.5 * (0.04 + 2.25))


def test_the_penalty_counts_only_violations():
    soft = SoftInequalities(G, 3.0, 0.5)
    g = np.array([-1.0, 2.0])
    assert float(soft.penalty(ca.DM(g))) == pytest.approx(3.0 * 2.0 + 0.5 * 4.0)
    assert soft.n_g == 2


@pytest.mark.parametrize(
    "function",
    [
        ca.Function("one_input", [Z], [Z[0]]),
        ca.Function("three_inputs", [Z, P, ca.SX.sym("q")], [Z[0]]),
        ca.Function("no_output", [Z, P], []),
    ],
    ids=["one input", "three inputs", "no output"],
)
def test_a_function_that_is_not_z_p_to_g_is_refused(function):
    with pytest.raises(ValueError) as error:
        SoftInequalities(function, 1.0)
    assert str(error.value) == "function must be a Function (z, P) -> g"


@pytest.mark.parametrize("l1, l2", [(0.0, 0.0), (-1.0, 0.0), (1.0, -1e-9)])
def test_the_weights_must_be_l1_positive_and_l2_not_negative(l1, l2):
    with pytest.raises(ValueError) as error:
        SoftInequalities(G, l1, l2)
    assert str(error.value) == f"needs l1 > 0 and l2 >= 0, got {l1} and {l2}"


def test_the_smallest_weights_are_accepted():
    soft = SoftInequalities(G, 1e-300, 0.0)
    assert (soft.l1, soft.l2) == (1e-300, 0.0)
