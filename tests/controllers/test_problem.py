"""Problem: what it checks of its functions and bounds, and the errors it gives."""

import casadi as ca
import pytest

from toolbox.controllers.optimizers import Problem, SoftInequalities

Z, P, Z3 = ca.SX.sym("z", 2), ca.SX.sym("P", 3), ca.SX.sym("z", 3)
COST = ca.Function("J", [Z, P], [ca.sumsqr(Z) + ca.sum1(P)])
RESIDUALS = ca.Function("r", [Z, P], [Z])


def make(**changes) -> Problem:
    return Problem(**{"cost": COST, "lower": [-1, -1], "upper": [1, 1], **changes})


def test_the_bounds_are_stored_as_float_arrays():
    problem = make(residuals=RESIDUALS)
    assert problem.lower.dtype == float and problem.upper.dtype == float
    assert (problem.n_z, problem.n_p) == (2, 3)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"cost": RESIDUALS},
         "cost must be a Function (z, P) -> scalar J, got 2 inputs and an output of 2 values"),
        ({"lower": [-1, -1, -1]}, "lower must have shape (2,), got (3,)"),
        ({"upper": [[1, 1]]}, "upper must have shape (2,), got (1, 2)"),
        ({"lower": [-1, 2]}, "lower must be <= upper entry by entry"),
        ({"residuals": ca.Function("r", [Z3, P], [Z3])},
         "residuals must take (z[2], P[3]), got (3, 3)"),
        ({"gauss_newton": ca.Function("gn", [Z, ca.SX.sym("P", 4)], [Z])},
         "gauss_newton must take (z[2], P[3]), got (2, 4)"),
        ({"inequalities": SoftInequalities(
            ca.Function("g", [Z, ca.SX.sym("P", 1)], [Z[0]]), 1.0)},
         "inequalities must take (z[2], P[3]), got (2, 1)"),
    ],
    ids=["cost", "lower", "upper", "order", "residuals z", "gauss_newton P", "inequalities P"],
)  # fmt: skip
def test_a_wrong_part_is_named_with_what_it_should_be(changes, message):
    with pytest.raises(ValueError) as error:
        make(**changes)
    assert str(error.value) == message
