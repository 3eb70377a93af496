"""The lock diagnoser, and the adaptive wrapper planning with the joints it finds locked."""

import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.controllers.adaptive import Adaptive
from toolbox.controllers.base import Controller
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import Sqp, SqpSettings
from toolbox.diagnosers.base import Diagnoser, Diagnosis
from toolbox.diagnosers.lock import LockDiagnoser, LockSettings
from toolbox.models.robot_arm import RobotArm2DOF
from toolbox.predictors.analytic import AnalyticPredictor

DT = 0.015


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF(dt=DT)


def nmpc(arm, lock_mask=True) -> NMPC:
    s = NMPCSettings(
        horizon=8, control_horizon=2, prediction_start="measured", offset_correction=False
    )
    return NMPC(
        AnalyticPredictor(arm, lock_mask=lock_mask),
        Sqp(SqpSettings(compile=False)),
        s,
        input_limits=arm.input_limits,
    )


def run(arm, controller, samples, lock_at=None, joint=1, reference=(0.6, 0.5)):
    """Closed loop on the arm; from sample ``lock_at`` joint ``joint`` stops at once and
    stays (the locked model of the arm, as the plant of a lock fault after its brake)."""
    locked = AnalyticPredictor(arm, n_substeps=20, lock_mask=True)
    free = np.ones(4)
    x = np.zeros(4)
    controller.reset(x)
    ref = np.tile(reference, (controller.preview + 1, 1))
    for k in range(samples):
        if k == lock_at:
            free[2 + joint] = 0.0
            x[2 + joint] = 0.0
        u, _ = controller.step(x, ref)
        x = locked.step(x, u, free)
    return x


def test_a_moving_joint_that_locks_is_found_within_a_few_samples(arm):
    inner = nmpc(arm)
    diagnoser = LockDiagnoser(inner)
    adaptive = Adaptive(inner, diagnoser=diagnoser)
    run(arm, adaptive, 40, lock_at=10)
    events = diagnoser.events()
    assert [e["joint"] for e in events] == [1]
    delay = events[0]["time"] - 10 * DT
    assert 0 < delay <= (LockSettings().n_samples + 1) * DT
    np.testing.assert_array_equal(adaptive.model_params(), [1, 1, 1, 0])
    assert adaptive.diagnostics()["lock_hat"].tolist() == [0.0, 1.0]


def test_no_lock_is_found_in_a_healthy_run(arm):
    inner = nmpc(arm)
    diagnoser = LockDiagnoser(inner)
    # a step and back: the joints stop and reverse, as the model predicts
    run(arm, Adaptive(inner, diagnoser=diagnoser), 60, reference=(0.3, -0.4))
    assert diagnoser.events() == []
    assert not diagnoser.locked.any()


def test_the_lock_aware_plan_holds_the_other_joint_on_its_reference(arm):
    """Joint 2 locks on its way; the adaptive plan brings joint 1 to its reference."""
    inner = nmpc(arm)
    x = run(arm, Adaptive(inner, diagnoser=LockDiagnoser(inner)), 120, lock_at=8)
    assert x[0] == pytest.approx(0.6, abs=2e-3)


def test_a_lock_finding_diagnoser_needs_a_model_with_a_lock_mask(arm):
    inner = nmpc(arm, lock_mask=False)
    with pytest.raises(ConfigError, match="no 'free' parameters"):
        Adaptive(inner, diagnoser=LockDiagnoser(inner))


def test_lock_settings_are_checked():
    with pytest.raises(ConfigError, match="rest_speed"):
        LockSettings(rest_speed=0.0)
    with pytest.raises(ConfigError, match="n_samples"):
        LockSettings(n_samples=0)


def test_robust_plans_against_a_locked_joint_scenario(arm):
    """scenarios x locks: one multiplier per scenario on [gains, free]; the lock scenario
    holds its joint, so its plan differs from the healthy one's."""
    from toolbox.controllers.robust import Robust

    inner = nmpc(arm)
    robust = Robust(inner, scenarios=[[1.0, 1.0]], locks=[1])
    np.testing.assert_array_equal(robust.scenarios, [[1, 1, 1, 1], [1, 1, 1, 0]])
    robust.reset(np.zeros(4))
    ref = np.tile((0.6, 0.5), (robust.preview + 1, 1))
    robust.observe(np.zeros(4))
    solution = robust.solve(np.zeros(4), ref, robust.model_params())
    plans = solution.extra[robust._key]["plans"]
    assert not np.allclose(plans[0], plans[1])
    assert len(solution.tracked_params) == 2
    with pytest.raises(ConfigError, match="^locks: .*no 'free' parameters"):
        Robust(nmpc(arm, lock_mask=False), scenarios=[[1.0, 1.0]], locks=[1])
    with pytest.raises(ValueError, match="locks: joint 2 out of range"):
        Robust(inner, scenarios=[[1.0, 1.0]], locks=[2])


class Fixed(Diagnoser):
    """The same diagnosis every sample: an alarm on tau2 with g = 0.8 (``effectiveness``)
    and b = 3 N m, and b = 5 N m on tau1 without an alarm."""

    n_u, n_y = 2, 2

    def __init__(self, effectiveness=(1.0, 0.8)):
        self.effectiveness = effectiveness

    def reset(self, x0):
        pass

    def update(self, t, y, x_hat, u_applied):
        out = Diagnosis.healthy(2, 2)
        out.alarm[:] = [False, True]
        out.effectiveness[:] = self.effectiveness
        out.bias[:] = [5.0, 3.0]
        return out

    def events(self):
        return []


def test_adaptive_plans_with_the_biases_of_alarmed_actuators_in_a_model_with_biases(arm):
    """A diagnoser's bias enters the plan only where it raised an alarm, and only in a
    model with input biases; the gains multiply as before."""
    f = AnalyticPredictor(arm, input_bias=True)
    inner = NMPC(f, Sqp(SqpSettings(compile=False)), NMPCSettings(horizon=4, control_horizon=1),
                 input_limits=arm.input_limits)  # fmt: skip
    adaptive = Adaptive(inner, AdaptiveSettingsFor([0, 1]), diagnoser=Fixed())
    adaptive.reset(np.zeros(4))
    adaptive.observe(np.zeros(4))
    np.testing.assert_array_equal(adaptive.model_params(), [1.0, 0.8, 0.0, 3.0])
    short = NMPCSettings(horizon=4, control_horizon=1)
    solver = Sqp(SqpSettings(compile=False))
    plain = NMPC(AnalyticPredictor(arm), solver, short, input_limits=arm.input_limits)
    without = Adaptive(plain, AdaptiveSettingsFor([0, 1]), diagnoser=Fixed())
    without.reset(np.zeros(4))
    without.observe(np.zeros(4))
    np.testing.assert_array_equal(without.model_params(), [1.0, 0.8])


def AdaptiveSettingsFor(actuators):
    from toolbox.controllers.adaptive import AdaptiveSettings

    return AdaptiveSettings(actuators=tuple(actuators))


def test_the_mass_matrix_isolates_a_lock_the_coupling_spreads(arm):
    """Both joints at rest; the shoulder is locked and the torque would move it. Through
    the inertia coupling (|m12| > m22 at th2 = 0.3) the model's elbow speed is off by more
    than its shoulder's: the velocity residual alone names the elbow, the torque that
    explains it (M e / dt) the shoulder."""
    x = np.array([0.2, 0.3, 0.0, 0.0])
    mass, bias = arm.rigid_body_terms()
    m = np.asarray(mass(x[:2]))
    assert abs(m[0, 1]) > m[1, 1]
    u = np.asarray(bias(x)).ravel() + [5.0, 0.0]  # the elbow held, 5 N m more on the shoulder
    found = {}
    for name, matrix in (("velocity", None), ("torque", mass)):
        diagnoser = LockDiagnoser(nmpc(arm), mass=matrix)
        diagnoser.reset(x)
        for k in range(LockSettings().n_samples + 1):
            diagnosis = diagnoser.update(k * DT, x[:2], x, None if k == 0 else u)
        found[name] = np.flatnonzero(diagnosis.locked).tolist()
    assert found == {"velocity": [1], "torque": [0]}


class PlanRecorder(Controller):
    """An inner controller on a model with biases whose own parameters are integers
    (gains 1 and 2, biases 0): it records the u0 it is reset with."""

    dt, preview, output_index = 0.015, 0, (0, 1)

    class Model:  # a stand-in for a prediction model with gains and biases
        n_u, n_p = 2, 4
        parameters = {"gain": slice(0, 2), "bias": slice(2, 4)}

        def part(self, name, key="predictor"):
            return AnalyticPredictor.part(self, name, key)

    predictor = Model()

    def __init__(self):
        self.reset_with = None

    def reset(self, x0, u0=None):
        self.reset_with = u0

    def observe(self, x):
        pass

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        raise NotImplementedError

    def model_params(self):
        return [1, 2, 0, 0]


def test_adaptive_multiplies_the_inner_gains_and_passes_the_reset_on():
    inner = PlanRecorder()
    adaptive = Adaptive(inner, AdaptiveSettingsFor([0, 1]), diagnoser=Fixed())
    adaptive.reset(np.zeros(4), u0=np.array([1.0, -1.0]))
    np.testing.assert_array_equal(inner.reset_with, [1.0, -1.0])
    np.testing.assert_array_equal(adaptive.model_params(), [1.0, 2.0, 0.0, 0.0])  # no diagnosis
    adaptive.observe(np.zeros(4))
    params = adaptive.model_params()
    assert params.dtype == float
    np.testing.assert_array_equal(params, [1.0, 1.6, 0.0, 3.0])  # the inner's 2 times 0.8


def test_a_monitor_resets_its_diagnoser_on_the_state_and_sums_their_non_finite_counts():
    from toolbox.controllers.adaptive import Monitor

    class Counting(Diagnoser):
        n_u, n_y = 2, 2

        def __init__(self, own):
            self.own, self.reset_with = own, None

        def reset(self, x0):
            self.reset_with = x0

        def update(self, t, y, x_hat, u_applied):
            return Diagnosis.healthy(2, 2)

        def events(self):
            return []

        def diagnostics(self):
            return dict(self.own)

    class Reporting(PlanRecorder):
        def __init__(self, own):
            super().__init__()
            self.own = own

        def diagnostics(self):
            return dict(self.own)

    diagnoser = Counting({"non_finite": 3, "residual": 1.0})
    monitor = Monitor(Reporting({"non_finite": 2, "cost": 4.0}), diagnoser)
    monitor.reset([0, 1, 0, 0])
    assert isinstance(diagnoser.reset_with, np.ndarray) and diagnoser.reset_with.dtype == float
    np.testing.assert_array_equal(diagnoser.reset_with, [0, 1, 0, 0])
    assert monitor.diagnostics() == {"non_finite": 5, "cost": 4.0, "residual": 1.0}
    quiet = Monitor(Reporting({"cost": 4.0}), Counting({}))
    assert quiet.diagnostics() == {"cost": 4.0, "non_finite": 0}


def test_a_monitor_feeds_its_diagnoser_the_readings_the_estimate_the_time_and_the_input():
    from toolbox.controllers.adaptive import Monitor
    from toolbox.controllers.base import Solution

    class Recording(Diagnoser):
        n_u, n_y = 2, 2

        def __init__(self):
            self.calls = []

        def reset(self, x0):
            self.calls = []

        def update(self, t, y, x_hat, u_applied):
            self.calls.append((t, y, x_hat, u_applied))
            return Diagnosis.healthy(2, 2)

        def events(self):
            return []

    class Committing(PlanRecorder):
        output_index = (1, 0)  # the readings are the two angles, in this order

        def commit(self, solution):
            return solution.u

    diagnoser = Recording()
    monitor = Monitor(Committing(), diagnoser)
    monitor.reset(np.zeros(4))
    monitor.observe([1, 2, 3, 4])
    monitor.commit(Solution(u=np.array([5, 6]), params=np.ones(2), cost=0.0))
    monitor.observe([2, 3, 4, 5])
    (t0, y0, x0, u0), (t1, y1, x1, u1) = diagnoser.calls
    assert (t0, t1) == (0.0, 0.015) and u0 is None
    np.testing.assert_array_equal(y0, [2.0, 1.0])
    assert x0.dtype == float and y1.dtype == float
    np.testing.assert_array_equal(x1, [2.0, 3.0, 4.0, 5.0])
    assert u1.dtype == float
    np.testing.assert_array_equal(u1, [5.0, 6.0])

    class Whole(Committing):
        output_index = None  # the readings are the whole state

    watched = Recording()
    whole = Monitor(Whole(), watched)
    whole.reset(np.zeros(4))
    whole.observe([1, 2, 3, 4])
    np.testing.assert_array_equal(watched.calls[0][1], [1.0, 2.0, 3.0, 4.0])

    class Undated(Committing):
        dt = None

    with pytest.raises(ValueError, match="a diagnoser needs the sampling period"):
        Monitor(Undated(), Recording())
    Undated.predictor = type("Model", (), {"dt": 0.02, "n_u": 2})
    assert Monitor(Undated(), Recording())._dt == 0.02


def test_adaptive_refuses_a_stack_it_cannot_plan_with_naming_what_is_wrong(arm):

    class Sized(Diagnoser):
        def __init__(self, n_u, finds_locks=False, locked=None):
            self.n_u, self.n_y, self._locks, self._locked = n_u, 2, finds_locks, locked

        @property
        def finds_locks(self):
            return self._locks

        def reset(self, x0):
            pass

        def update(self, t, y, x_hat, u_applied):
            out = Diagnosis.healthy(self.n_u, 2)
            if self._locked is not None:
                out.locked = self._locked
            return out

        def events(self):
            return []

    class Unread(PlanRecorder):
        output_index = None

    with pytest.raises(ValueError, match="^Adaptive needs an inner controller with a prediction"):
        Adaptive(Unread(), AdaptiveSettingsFor([0, 1]), diagnoser=Sized(2))
    with pytest.raises(ValueError, match=r"^actuators \[2\] out of range for 2 model gains"):
        Adaptive(PlanRecorder(), AdaptiveSettingsFor([2]), diagnoser=Sized(2))
    with pytest.raises(ConfigError, match="^diagnoser: diagnoses 3 actuators, the model has 2$"):
        Adaptive(PlanRecorder(), AdaptiveSettingsFor([0, 1]), diagnoser=Sized(3))
    with pytest.raises(ConfigError, match="^diagnoser: .*no 'free' parameters"):
        Adaptive(PlanRecorder(), AdaptiveSettingsFor([0, 1]), diagnoser=Sized(2, True))
    # before any reset, a model with biases plans with the inner's own (added 0)
    biased = Adaptive(PlanRecorder(), AdaptiveSettingsFor([0, 1]), diagnoser=Sized(2))
    np.testing.assert_array_equal(biased.model_params(), [1.0, 2.0, 0.0, 0.0])
    # a lock given as 0/1 numbers is a mask, not indices: joint 1 held, joint 0 free
    inner = nmpc(arm)
    locking = Adaptive(inner, AdaptiveSettingsFor([0, 1]), diagnoser=Sized(2, True, [0, 1]))
    locking.reset(np.zeros(4))
    locking.observe(np.zeros(4))
    free = inner.predictor.parameters["free"]
    np.testing.assert_array_equal(locking.model_params()[free], [1.0, 0.0])


class BiasedInner(PlanRecorder):
    def model_params(self):
        return [1, 1, 0.5, 0.25]  # its own biases, N m


def test_adaptive_adds_the_diagnosed_bias_to_the_models_own():
    healthy_gains = Fixed(effectiveness=(1.0, 1.0))
    adaptive = Adaptive(BiasedInner(), AdaptiveSettingsFor([0, 1]), diagnoser=healthy_gains)
    adaptive.reset(np.zeros(4))
    adaptive.observe(np.zeros(4))
    np.testing.assert_array_equal(adaptive.model_params(), [1.0, 1.0, 0.5, 3.25])


def test_adaptive_settings_name_the_actuators_key():
    with pytest.raises(ConfigError, match="^actuators: needs at least one actuator$"):
        AdaptiveSettingsFor([])
    for given in ([0, 0], [-1]):
        with pytest.raises(
            ConfigError, match=rf"^actuators: must be distinct indices >= 0, got \[{given[0]}"
        ):
            AdaptiveSettingsFor(given)
