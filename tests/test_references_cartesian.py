"""End-effector references: the path of the frame, the rest posture, checks and tool signals."""

from pathlib import Path

import numpy as np
import pytest

from toolbox import registry
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers.base import Controller, Solution
from toolbox.experiment import Rig, run_closed_loop
from toolbox.models import RobotArm2DOF
from toolbox.models.urdf_arm import UrdfArm
from toolbox.references import CartesianReference, WaypointReference, tool_signals

ARM2DOF_URDF = Path(__file__).parents[1] / "examples/robots/arm2dof.urdf"
PATH = CartesianReference(
    frame="tip",
    positions_m=((0.3, 0.0, -0.45), (0.45, 0.1, -0.2), (0.2, -0.1, -0.5)),
    times=(0.5, 2.0, 3.0),
)


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF(n_substeps=1)


def test_the_frame_reaches_each_position_at_its_time_and_holds_the_ends():
    for profile in ("min_jerk", "linear"):
        ref = CartesianReference("tip", PATH.positions_m, PATH.times, profile)
        at = ref.tool_sample([0.0, 0.5, 2.0, 3.0, 9.0])
        expected = [PATH.positions_m[i] for i in (0, 0, 1, 2, 2)]
        np.testing.assert_allclose(at, expected, atol=1e-15)
        # halfway through a segment both profiles are at the midpoint
        np.testing.assert_allclose(ref.tool_sample(1.25), [[0.375, 0.05, -0.325]], atol=1e-15)


@pytest.mark.parametrize("profile", ["min_jerk", "linear"])
def test_the_path_is_the_waypoint_path_of_the_same_table(profile):
    """Same times and rows, in m instead of deg: the same numbers as a waypoint reference."""
    ref = CartesianReference("tip", PATH.positions_m, PATH.times, profile)
    waypoints = WaypointReference(PATH.times, PATH.positions_m, profile)
    t = np.linspace(-0.5, 4.0, 91)
    np.testing.assert_allclose(ref.tool_sample(t), np.rad2deg(waypoints.sample(t)), rtol=1e-13)
    np.testing.assert_allclose(
        ref.tool_velocity(t), np.rad2deg(waypoints.velocity(t)), rtol=1e-13, atol=1e-15
    )


def test_the_tool_velocity_is_the_derivative_of_the_path():
    t, h = np.linspace(0.6, 2.9, 40), 1e-6
    numeric = (PATH.tool_sample(t + h) - PATH.tool_sample(t - h)) / (2 * h)
    np.testing.assert_allclose(PATH.tool_velocity(t), numeric, atol=1e-7)
    assert np.abs(PATH.tool_velocity(np.array([0.0, 0.5, 2.0, 3.0, 5.0]))).max() < 1e-12
    linear = CartesianReference("tip", PATH.positions_m, PATH.times, "linear")
    np.testing.assert_allclose(linear.tool_velocity([1.0]), [[0.15 / 1.5, 0.1 / 1.5, 0.25 / 1.5]])


def test_the_joint_reference_is_the_rest_posture_set_from_the_initial_state():
    with pytest.raises(ValueError, match="no rest posture yet.*with_rest"):
        PATH.sample([0.0])
    ref = PATH.with_rest(np.deg2rad([10.0, -20.0]))
    assert ref.rest_deg == pytest.approx((10.0, -20.0)) and PATH.rest_deg is None
    assert ref.n_y == 2
    np.testing.assert_allclose(ref.sample([0.0, 1.0, 7.0]), np.deg2rad([[10, -20]] * 3))
    assert np.array_equal(ref.velocity([0.0, 1.0]), np.zeros((2, 2)))
    # a rest posture the config gives stays
    given = CartesianReference(rest_deg=(5.0, 5.0))
    assert given.with_rest(np.zeros(2)) is given


def test_segments_are_the_times_of_the_positions():
    np.testing.assert_array_equal(PATH.segment_times(10.0), [0.5, 2.0, 3.0])


def test_the_config_reads_a_cartesian_reference_and_it_round_trips():
    data = {"type": "cartesian", "frame": "elbow", "positions_m": [[0.1, 0, -0.2]], "times": [0]}
    config = ExperimentConfig.from_dict({"reference": data})
    assert config.reference == CartesianReference("elbow", ((0.1, 0.0, -0.2),), (0.0,))
    kind = registry.tagged("references", default="steps")
    ref = config.reference.with_rest([0.1, 0.2])
    assert ExperimentConfig.from_dict({"reference": kind.dump(ref)}).reference == ref


@pytest.mark.parametrize(
    "reference, message",
    [
        ({"frame": "hand"}, r"reference.frame: unknown frame 'hand'.*elbow, tip"),
        ({"rest_deg": [1, 2, 3]}, "reference.rest_deg: the plant has 2 outputs"),
        ({"positions_m": [[0, 0, 0], [0, 1]]}, r"reference.positions_m\[1\]: needs 3 finite"),
        ({"positions_m": [[0, 0, 0]]}, "reference.positions_m: needs one row per time"),
        ({"times": [2, 1]}, "reference.times: must be >= 0 and strictly increasing"),
        ({"profile": "cubic"}, "reference.profile"),
        ({"frame": ""}, "reference.frame: needs the name of a frame"),
    ],
)
def test_bad_cartesian_references_name_the_key(arm, reference, message):
    with pytest.raises(ConfigError, match=message):
        config = ExperimentConfig.from_dict({"reference": {"type": "cartesian", **reference}})
        try:
            config.reference.check(arm)
        except ConfigError as err:
            raise err.within("reference") from None


def test_tool_signals_are_the_reference_and_the_frame_of_the_states(arm):
    time = np.arange(4) * 0.5
    angles = np.array([[0.0, 0.0], [0.5, -0.2], [1.0, 0.4], [-0.3, 1.2]])
    states = np.hstack([angles, np.ones_like(angles)])
    signals = tool_signals(PATH, arm, time, states)
    references, positions = signals["tool_references"], signals["tool_positions"]
    assert "tool_orientation_errors" not in signals  # the path leaves the orientation free
    np.testing.assert_allclose(references, PATH.tool_sample(time))
    l1, l2 = arm.params.l1, arm.params.l2
    s1, s12 = angles[:, 0], angles.sum(axis=1)
    expected = np.column_stack(
        [
            l1 * np.sin(s1) + l2 * np.sin(s12),
            np.zeros(4),
            -l1 * np.cos(s1) - l2 * np.cos(s12),
        ]
    )
    np.testing.assert_allclose(positions, expected, atol=1e-15)
    assert references.shape == positions.shape == (4, 3)
    assert tool_signals(WaypointReference(), arm, time, states) == {}


class Hold(Controller):
    """Zero torque: the arm swings under gravity."""

    preview = 2
    reference_velocities = False

    def reset(self, x0, u0=None):
        pass

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        return Solution(u=np.zeros(2), params=params, cost=0.0, success=True)

    def commit(self, solution):
        return solution.u

    def model_params(self):
        return np.ones(2)


def test_a_run_of_a_urdf_arm_gets_tool_signals_and_its_joint_limit_margins():
    plant = UrdfArm(ARM2DOF_URDF, dt=0.015, n_substeps=2)
    ref = CartesianReference("link2", ((0.2, 0.0, -0.2),), (0.0,), rest_deg=(30.0, -20.0))
    x0 = np.array([0.5, -0.3, 0.0, 0.0])
    result = run_closed_loop(Rig(plant, Hold(), ref, x0=x0), 0.15)
    signals = tool_signals(ref, plant, result.time, result.states)
    np.testing.assert_array_equal(result.tool_references, signals["tool_references"])
    np.testing.assert_array_equal(result.tool_positions, signals["tool_positions"])
    np.testing.assert_allclose(result.references, np.deg2rad([[30.0, -20.0]] * 11))
    assert result.tool_positions.shape == (11, 3)
    # link2 is at the elbow: link1's length from the shoulder whatever the posture
    lengths = np.linalg.norm(result.tool_positions, axis=1)
    np.testing.assert_allclose(lengths, lengths[0], rtol=1e-12)
    assert result.metrics()["tool"]["max_mm"] > 0
    # the URDF's limits are +-3.1416 rad on both joints
    margins = result.metrics()["joint_limits"]
    expected = np.rad2deg(3.1416 - np.abs(result.outputs)).min(axis=0)
    assert margins["margin_deg"] == pytest.approx(dict(zip(plant.joint_names, expected)))
    assert margins["worst_joint"] == plant.joint_names[int(np.argmin(expected))]


# -- circle ------------------------------------------------------------------------


def test_a_circle_starts_where_the_frame_is_and_comes_back():
    from toolbox.references import CircleReference

    circle = CircleReference(radius_m=0.1, period_s=4.0, start_time=0.5, phase_deg=90.0)
    placed = circle.at_start(np.zeros(2), [0.3, 0.0, -0.4])
    np.testing.assert_allclose(placed.center_m, [0.3, -0.1, -0.4])  # phase 90: start on +y
    np.testing.assert_allclose(placed.rest_deg, [0.0, 0.0])
    t = np.linspace(0.0, 5.0, 501)
    path = placed.tool_sample(t)
    np.testing.assert_allclose(path[t <= 0.5], np.tile([0.3, 0.0, -0.4], ((t <= 0.5).sum(), 1)))
    np.testing.assert_allclose(path[-1], [0.3, 0.0, -0.4], atol=1e-15)
    radius = np.linalg.norm(path - np.asarray(placed.center_m), axis=1)
    np.testing.assert_allclose(radius, 0.1, rtol=1e-12)
    assert np.all(path[:, 2] == -0.4)  # in the xy plane
    # halfway through the turn (min_jerk is symmetric) the frame is opposite its start
    np.testing.assert_allclose(placed.tool_sample([2.5])[0], [0.3, -0.2, -0.4], atol=1e-12)


@pytest.mark.parametrize("profile", ["min_jerk", "constant"])
def test_the_circle_velocity_is_the_derivative_of_its_path(profile):
    from toolbox.references import CircleReference

    circle = CircleReference(
        radius_m=0.1, period_s=2.0, start_time=0.2, plane="yz", phase_deg=30.0,
        center_m=(0.1, 0.2, 0.3), rest_deg=(0.0, 0.0), profile=profile, turns=1.5,
    )  # fmt: skip
    t, h = np.linspace(0.25, 3.1, 40), 1e-6
    numeric = (circle.tool_sample(t + h) - circle.tool_sample(t - h)) / (2 * h)
    np.testing.assert_allclose(circle.tool_velocity(t), numeric, atol=1e-7)
    ends = circle.tool_velocity([0.1, 3.3])
    np.testing.assert_array_equal(ends, np.zeros((2, 3)))
    speed = np.linalg.norm(circle.tool_velocity([0.2 + 1.5]), axis=1)[0]  # the middle
    mean = 2 * np.pi * 0.1 / 2.0
    assert speed == pytest.approx(1.875 * mean if profile == "min_jerk" else mean, rel=1e-12)
    np.testing.assert_array_equal(circle.segment_times(10.0), [0.0, 0.2, 3.2])


def test_circle_settings_are_checked():
    from toolbox.references import CircleReference

    for key, value in (("radius_m", 0.0), ("period_s", -1.0), ("plane", "xx"),
                       ("center_m", (0.0, 1.0)), ("start_time", -0.1)):  # fmt: skip
        with pytest.raises(ConfigError, match=key):
            CircleReference(**{key: value})
    with pytest.raises(ValueError, match="no centre yet"):
        CircleReference(rest_deg=(0.0, 0.0)).tool_sample([0.0])


def test_the_orientation_is_roll_pitch_yaw_about_the_world_axes():
    from scipy.spatial.transform import Rotation

    from toolbox.references import CartesianReference, CircleReference

    rpy = (10.0, -20.0, 130.0)
    expected = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()  # extrinsic x, y, z
    for cls in (CartesianReference, CircleReference):
        reference = cls(orientation_rpy_deg=rpy)
        np.testing.assert_allclose(reference.tool_rotation(), expected, atol=1e-15)
        assert cls().tool_rotation() is None
        with pytest.raises(ConfigError, match="orientation_rpy_deg"):
            cls(orientation_rpy_deg=(1.0, 2.0))
