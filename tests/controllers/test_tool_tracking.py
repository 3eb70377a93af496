"""The NMPC tracking a frame's position: Gauss-Newton rows, sizes, a short closed loop."""

import casadi as ca
import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import Sqp, SqpSettings
from toolbox.controllers.optimizers.rti import Rti, RtiSettings
from toolbox.models.robot_arm import RobotArm2DOF
from toolbox.predictors.analytic import AnalyticPredictor


def tip(arm: RobotArm2DOF) -> ca.Function:
    """The 2-DOF arm's tip in its plane (x, 0, z), m, angles from the downward vertical."""
    p, q = arm.params, ca.SX.sym("q", 2)
    x = p.l1 * ca.sin(q[0]) + p.l2 * ca.sin(q[0] + q[1])
    z = -p.l1 * ca.cos(q[0]) - p.l2 * ca.cos(q[0] + q[1])
    return ca.Function("frame_position", [q], [ca.vertcat(x, 0, z)], ["q"], ["p"])


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF(dt=0.015)


def settings(**extra) -> NMPCSettings:
    return NMPCSettings(horizon=6, control_horizon=2, move_max=(20.0, 10.0), **extra)


def pose(arm: RobotArm2DOF) -> ca.Function:
    """The tip's [p, vec R] (12,), as the NMPC tracks a frame with its orientation."""
    q = ca.SX.sym("q", 2)
    position, rotation = arm.frame_pose("tip")(q)
    return ca.Function("frame_pose", [q], [ca.vertcat(position, ca.vec(rotation))])


#: The tracked frame: its function, and the reference columns per step beside the posture
TOOLS = {"position": (tip, 3), "orientation": (pose, 12)}


def random_problem(arm, tool, rng):
    """(P, z) of a 6-step problem at random: state, torque, offset, reference, moves."""
    nmpc = NMPC(AnalyticPredictor(arm), Sqp(), settings(), input_limits=arm.input_limits,
                tool=tool(arm))  # fmt: skip
    ref = [rng.normal(size=(6, 2)) * 0.2, rng.normal(size=(6, 3)) * 0.3]
    if tool is pose:  # a reference orientation, column by column
        target = np.asarray(arm.frame_pose("tip")(rng.normal(size=2))[1]).ravel(order="F")
        ref.append(np.tile(target, (6, 1)))
    packed = nmpc.pack(rng.normal(size=4) * 0.3, rng.normal(size=2) * 10,
                       [0.01, -0.02], np.hstack(ref), [1.0, 1.0])  # fmt: skip
    return nmpc, packed, rng.uniform(-5, 5, nmpc.n_z)


@pytest.mark.parametrize("kind", TOOLS)
def test_gauss_newton_rows_with_a_tool_match_the_residual_jacobian(arm, kind):
    tool, _ = TOOLS[kind]
    rng = np.random.default_rng(3)
    for _ in range(3):
        nmpc, packed, z = random_problem(arm, tool, rng)
        residuals, gn = nmpc.residual_function(), nmpc.gauss_newton_function()
        z_sym, p_sym = ca.SX.sym("z", nmpc.n_z), ca.SX.sym("P", residuals.nnz_in(1))
        jac = ca.Function(
            "residual_jacobian", [z_sym, p_sym], [ca.jacobian(residuals(z_sym, p_sym), z_sym)]
        )
        r, d = np.asarray(residuals(z, packed)).ravel(), np.asarray(jac(z, packed))
        cost, g, h, _ = (np.asarray(v) for v in gn(z, packed))
        assert cost.item() == pytest.approx(r @ r, rel=1e-12)
        np.testing.assert_allclose(g.ravel(), d.T @ r, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(h, d.T @ d, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("kind", TOOLS)
def test_the_stages_with_a_tool_sum_to_the_cost(arm, kind):
    """The multiple-shooting form has the tool rows: its stages sum to J(z, P)."""
    tool, n_tool = TOOLS[kind]
    rng = np.random.default_rng(5)
    for _ in range(3):
        nmpc, packed, z = random_problem(arm, tool, rng)
        problem = nmpc.problem(frozenset({"shooting"}))
        shooting = problem.shooting
        assert shooting.stage.nnz_in(2) == 2 + 2 + n_tool + 2  # e, rest posture, tool, p
        state, q, total = shooting.initial(packed), shooting.stage_params(packed), 0.0
        for k in range(shooting.n_stages):
            move = z[2 * k : 2 * k + 2] if k < shooting.n_controlled else np.zeros(2)
            state, rows = shooting.stage(state, move, q[:, k])
            total += float(np.sum(np.asarray(rows) ** 2))
        assert total == pytest.approx(float(problem.cost(z, packed)), rel=1e-12)


def test_the_tool_rows_are_the_position_error_in_mm(arm):
    """With zero posture weights, one stage's tool rows are sqrt(w) * 1000 * (p - r)."""
    s = settings(posture_weights=(0.0, 0.0), tool_weights=(4.0, 1.0, 9.0))
    nmpc = NMPC(AnalyticPredictor(arm), Sqp(), s, input_limits=arm.input_limits, tool=tip(arm))
    x = np.array([0.3, 0.4, 0.0, 0.0])
    target = np.array([0.1, 0.02, -0.5])
    ref = np.hstack([np.zeros((6, 2)), np.tile(target, (6, 1))])
    rows = np.asarray(nmpc.residual_function()(np.zeros(nmpc.n_z),
                      nmpc.pack(x, np.zeros(2), np.zeros(2), ref, [1, 1]))).ravel()  # fmt: skip
    first = AnalyticPredictor(arm).step(x, np.zeros(2))[:2]
    expected = np.array([2.0, 1.0, 3.0]) * 1000 * (np.asarray(tip(arm)(first)).ravel() - target)
    # rows: 2 moves x 2 inputs, then per step 2 posture, 2 change and 3 tool rows
    np.testing.assert_allclose(rows[4 + 4 : 4 + 7], expected, rtol=1e-12)


@pytest.mark.parametrize(
    "optimizer",
    [Sqp(SqpSettings(compile=False)), Rti(RtiSettings("multiple_shooting", compile=False))],
    ids=["sqp", "rti_multiple_shooting"],
)
def test_tool_tracking_closes_the_loop_on_the_tip(arm, optimizer):
    """From rest, the tip goes to a point 5 cm away and holds it within 1 mm (the
    single-shooting SQP and the multiple-shooting RTI)."""
    f = AnalyticPredictor(arm)
    nmpc = NMPC(f, optimizer, settings(), input_limits=arm.input_limits,
                tool=tip(arm), tool_frame="tip")  # fmt: skip
    x0 = np.array([0.4, 0.6, 0.0, 0.0])
    arm.reset(x0)
    nmpc.reset(x0, u0=arm.holding_torque(0.4, 0.6))
    start = np.asarray(tip(arm)(x0[:2])).ravel()
    target = start + np.array([0.05, 0.0, 0.03])
    ref = np.hstack([np.tile(x0[:2], (7, 1)), np.tile(target, (7, 1))])
    x = x0
    for _ in range(120):
        u, _ = nmpc.step(x, ref)
        x = arm.step(u)
    error = np.linalg.norm(np.asarray(tip(arm)(x[:2])).ravel() - target)
    assert error < 1e-3
    assert nmpc.tool_frame == "tip"


def test_a_tool_that_does_not_fit_is_refused(arm):
    q = ca.SX.sym("q", 3)
    wrong = ca.Function("frame_position", [q], [q[:2]])
    with pytest.raises(ValueError, match="tool must map the 2 controlled angles"):
        NMPC(AnalyticPredictor(arm), Sqp(), settings(), input_limits=arm.input_limits, tool=wrong)
    with pytest.raises(ConfigError, match="velocity_weights"):
        NMPC(AnalyticPredictor(arm), Sqp(), settings(velocity_weights=(1.0, 1.0)),
             input_limits=arm.input_limits, tool=tip(arm))  # fmt: skip


def test_an_orientation_reference_turns_the_tip_the_right_way(tmp_path):
    """The tip's frame is turned about y by 90 deg - (th1 + th2): asked for 10 deg less
    pitch, with no weight on its position, the arm turns th1 + th2 by +10 deg."""
    from toolbox.config import ExperimentConfig
    from toolbox.experiment import run_experiment

    start = np.array([0.4, 0.6])
    pitch = 90.0 - np.rad2deg(start.sum()) - 10.0
    config = ExperimentConfig.from_dict({
        "duration": 1.5,
        "plant": {"initial_state": [*start, 0.0, 0.0]},
        "reference": {"type": "cartesian", "frame": "tip", "times": [0.1, 0.6],
                      "positions_m": [[0.3, 0.0, -0.4], [0.3, 0.0, -0.4]],
                      "orientation_rpy_deg": [0.0, pitch, 0.0]},
        "controller": {"optimizer": "sqp", "sqp": {"compile": False},
                       "nmpc": {"horizon": 10, "control_horizon": 3,
                                "prediction_start": "measured", "offset_correction": False,
                                "tool_weights": [0.0, 0.0, 0.0],
                                "posture_weights": [0.0, 0.0]}},
    })  # fmt: skip
    result = run_experiment(config)
    turned = np.rad2deg(result.states[-1, :2].sum() - start.sum())
    assert turned == pytest.approx(10.0, abs=0.3)
    assert result.tool_orientation_errors[0] == pytest.approx(10.0, abs=1e-9)
    tool = result.metrics()["tool"]
    assert tool["orientation_max_deg"] == pytest.approx(10.0, abs=1e-9)
    assert result.tool_orientation_errors[-1] < 0.3
    from toolbox.result import Result

    loaded = Result.load(result.save(tmp_path / "run"))
    np.testing.assert_array_equal(loaded.tool_orientation_errors, result.tool_orientation_errors)


def test_the_orientation_rows_are_the_rotation_vector_from_the_reference_in_deg():
    """R = R_r A(axis, theta): vee(R_r' R - R' R_r) / 2 = sin(theta) axis, weighted in deg;
    the position rows come first, in mm."""
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from toolbox.controllers.nmpc_problem import _tool_rows

    s = SimpleNamespace(tool_weights=(1.0, 4.0, 9.0), orientation_weights=(1.0, 0.25, 4.0))
    target = Rotation.from_euler("zyx", [40, -25, 70], degrees=True).as_matrix()
    axis = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    turn = Rotation.from_rotvec(0.3 * axis).as_matrix()
    p, r_p = np.array([0.4, -0.1, 0.25]), np.array([0.401, -0.102, 0.253])
    y = np.concatenate([p, (target @ turn).ravel(order="F")])
    r = np.concatenate([r_p, target.ravel(order="F")])
    rows = np.asarray(ca.DM(_tool_rows(s, ca.DM(y), ca.DM(r)))).ravel()
    np.testing.assert_allclose(rows[:3], [1.0, 2.0, 3.0] * (p - r_p) * 1e3, rtol=1e-12)
    expected = np.rad2deg(np.sin(0.3) * axis) * [1.0, 0.5, 2.0]
    np.testing.assert_allclose(rows[3:], expected, rtol=1e-12)


@pytest.mark.parametrize("kind", TOOLS)
def test_joint_limits_beside_a_tracked_frame_take_the_frames_reference_layout(arm, kind, rng):
    """The limits' function reads the same P as the cost, whose reference rows carry the
    frame's columns: its joint-1 row is the angle past the limit, in deg."""
    from toolbox.controllers.nmpc import PositionLimits

    limits = PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(5.0, 90.0))
    tool, _ = TOOLS[kind]
    nmpc = NMPC(AnalyticPredictor(arm), Sqp(SqpSettings(compile=False)),
                settings(joint_limits=limits), input_limits=arm.input_limits,
                tool=tool(arm))  # fmt: skip
    problem = nmpc.problem()
    _, packed, _ = random_problem(arm, tool, rng)
    g = np.asarray(problem.inequalities.function(np.zeros(nmpc.n_z), packed)).ravel()
    assert g.size == problem.inequalities.n_g and np.all(np.isfinite(g))
