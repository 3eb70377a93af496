"""Which functions each optimizer compiles, and with which flags: the real-time hot spots
get the fast flags (``hot``: the size-dependent choice of codegen.compile_function).

compile_function is replaced by a recorder that returns the function itself, so no
compiler runs here; codegen's own tests cover what it does with the flags."""

import dataclasses

import numpy as np
import pytest

from toolbox.controllers import NMPC, Bobyqa, Ipopt, Rti, Sqp
from toolbox.controllers.codegen import DEFAULT_FLAGS, FAST_FLAGS
from toolbox.controllers.nmpc import PositionLimits
from toolbox.controllers.optimizers import bobyqa, ipopt, rti, sqp
from toolbox.controllers.optimizers.bobyqa import BobyqaSettings
from toolbox.controllers.optimizers.ipopt import IpoptSettings
from toolbox.controllers.optimizers.rti import RtiSettings
from toolbox.controllers.optimizers.sqp import SqpSettings
from toolbox.diagnosers import Momentum, MomentumSettings, momentum
from toolbox.estimators import ekf
from toolbox.estimators.ekf import EKF, EKFSettings
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS

SHORT = dataclasses.replace(PRESETS["table2"], horizon=6, control_horizon=2)
LIMITED = dataclasses.replace(
    SHORT, joint_limits=PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(20.0, 90.0))
)


@pytest.fixture
def compiled(monkeypatch):
    """The (function name, flags, hot, options) of every compile_function call."""
    calls = []

    class Calls(list):
        def record(self, function, flags=DEFAULT_FLAGS, directory=None, options=None, hot=False):
            self.append((function.name(), tuple(flags), hot, options))
            return function

    calls = Calls()
    for module in (bobyqa, ipopt, rti, sqp):
        monkeypatch.setattr(module, "compile_function", calls.record)
    return calls


def built(optimizer, settings=SHORT):
    nmpc = NMPC(AnalyticPredictor(RobotArm2DOF()), optimizer, settings)
    nmpc.reset(np.zeros(4), u0=np.zeros(2))
    return nmpc


COST = ("nmpc_cost", DEFAULT_FLAGS, False, None)
STAGED = ("staged_objective", DEFAULT_FLAGS, False, None)  # the RTI's: one stage in its C
FD = {"enable_fd": True}  # IPOPT: finite differences, so that CasADi can build derivatives

#: optimizer -> the compile_function calls it makes, in order
CHOICES = {
    "rti condensed: the Gauss-Newton function hot": (
        lambda: Rti(RtiSettings(compile=True)),
        [STAGED, ("nmpc_gauss_newton", FAST_FLAGS, True, None)],
    ),
    "rti multiple shooting: the stage linearization hot": (
        lambda: Rti(RtiSettings("multiple_shooting", compile=True)),
        [STAGED, ("rti_stage", FAST_FLAGS, True, None)],
    ),
    "sqp: the Gauss-Newton function fast": (
        lambda: Sqp(SqpSettings(compile=True)),
        [COST, ("nmpc_gauss_newton", FAST_FLAGS, False, None)],
    ),
    "ipopt: both with finite differences": (
        lambda: Ipopt(IpoptSettings(compile=True)),
        [("nmpc_cost", DEFAULT_FLAGS, False, FD), ("nmpc_gauss_newton", FAST_FLAGS, False, FD)],
    ),
    "bobyqa: its objective": (lambda: Bobyqa(BobyqaSettings(compile=True)), [COST]),
}


@pytest.mark.parametrize("optimizer, calls", CHOICES.values(), ids=CHOICES.keys())
def test_each_optimizer_compiles_its_functions_with_their_flags(compiled, optimizer, calls):
    built(optimizer())
    assert compiled == calls


def test_rti_compiles_nothing_when_told_not_to(compiled):
    built(Rti(RtiSettings(compile=False)))
    built(Rti(RtiSettings("multiple_shooting", compile=False)))
    assert compiled == []


def test_the_soft_sqp_compiles_its_merit_gauss_newton_and_linearization_fast(compiled):
    built(Sqp(SqpSettings(compile=True)), LIMITED)
    names = [c[0] for c in compiled]
    assert len(names) == 3 and names[1] == "nmpc_gauss_newton"
    assert all(c[1:] == (FAST_FLAGS, False, None) for c in compiled)


def test_the_ekf_step_and_the_momentum_sample_are_compiled_hot(monkeypatch, compiled):
    """Each runs once per sample in a closed loop: hot, so that a large one (a 7-joint
    arm's) gets the optimizing flags and its smaller machine code. The fit to the
    readings' sensitivity runs only in the samples of a fit: not hot (a 6-joint arm's
    takes over a minute of gcc at the hot flags); the momentum observer builds it only
    with ``identification: readings``."""
    for module in (ekf, momentum):
        monkeypatch.setattr(module, "compile_function", compiled.record)
    arm = RobotArm2DOF()
    EKF(AnalyticPredictor(arm), [0, 1], [0, 1], [1e-6, 1e-6], EKFSettings(compile=True))
    Momentum(arm, MomentumSettings(compile=True))
    Momentum(arm, MomentumSettings(compile=True, identification="momentum"))
    assert compiled == [
        ("ekf_step", FAST_FLAGS, True, None),
        ("momentum_sample", FAST_FLAGS, True, None),
        ("momentum", FAST_FLAGS, False, None),
        ("momentum_sensitivity", FAST_FLAGS, False, None),
        ("momentum_sample", FAST_FLAGS, True, None),
        ("momentum", FAST_FLAGS, False, None),
    ]
