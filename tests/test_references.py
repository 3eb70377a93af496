"""References: values, derivatives, segments, preview and bad input of every type."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers.base import Controller, Solution
from toolbox.experiment import Rig, run_closed_loop
from toolbox.models import RobotArm2DOF
from toolbox.references import (
    CsvReference,
    SineReference,
    StepReference,
    WaypointReference,
    segment_samples,
)

WAYPOINTS = WaypointReference(
    times=(0.5, 2.0, 3.0), angles_deg=((10.0, 0.0), (40.0, -30.0), (-20.0, 30.0))
)


def write_csv(folder, text, name="path.csv"):
    path = folder / name
    path.write_text(text)
    return path


def finite_difference(reference, t, h=1e-6):
    return (reference.sample(t + h) - reference.sample(t - h)) / (2 * h)


def test_waypoints_reach_each_row_at_its_time_and_hold_the_first_and_last():
    for profile in ("min_jerk", "linear"):
        ref = WaypointReference(WAYPOINTS.times, WAYPOINTS.angles_deg, profile)
        at = np.rad2deg(ref.sample([0.0, 0.5, 2.0, 3.0, 9.0]))
        np.testing.assert_allclose(at, [[10, 0], [10, 0], [40, -30], [-20, 30], [-20, 30]])
    # halfway through a segment both profiles are at the midpoint (the quintic is symmetric)
    np.testing.assert_allclose(np.rad2deg(WAYPOINTS.sample(1.25)), [[25.0, -15.0]], atol=1e-12)


def test_min_jerk_has_zero_velocity_at_the_waypoints_and_matches_finite_differences():
    assert np.abs(WAYPOINTS.velocity(np.array(WAYPOINTS.times))).max() < 1e-9
    assert np.abs(WAYPOINTS.velocity([0.0, 0.2, 5.0])).max() == 0.0
    t = np.linspace(0.6, 2.9, 40)
    np.testing.assert_allclose(WAYPOINTS.velocity(t), finite_difference(WAYPOINTS, t), atol=1e-6)
    # and zero acceleration at the waypoints
    h = 1e-5
    accel = (WAYPOINTS.velocity(np.array([2.0 + h])) - WAYPOINTS.velocity([2.0 - h])) / (2 * h)
    assert np.abs(accel).max() < 1e-3


def test_linear_waypoints_move_at_the_segment_slope():
    ref = WaypointReference(WAYPOINTS.times, WAYPOINTS.angles_deg, "linear")
    np.testing.assert_allclose(np.rad2deg(ref.velocity([1.0, 2.5])), [[20, -20], [-60, 60]])
    t = np.array([0.7, 1.9, 2.4])
    np.testing.assert_allclose(ref.velocity(t), finite_difference(ref, t), atol=1e-6)


def test_sine_values_derivatives_and_periods():
    ref = SineReference(
        amplitude_deg=(30.0, 10.0),
        frequency_hz=(0.5, 0.25),
        offset_deg=(5.0, -5.0),
        phase_deg=(0.0, 90.0),
    )
    np.testing.assert_allclose(np.rad2deg(ref.sample([0.0, 0.5])), [[5, 5], [35, -5 + 10 / 2**0.5]])
    t = np.linspace(0, 7, 30)
    np.testing.assert_allclose(ref.velocity(t), finite_difference(ref, t), atol=1e-7)
    # segments: periods of the slowest frequency (4 s)
    assert ref.segment_times(10.0).tolist() == [0.0, 4.0, 8.0]


def test_csv_interpolates_linearly_and_holds_its_ends(tmp_path):
    path = write_csv(tmp_path, "t,q1,q2\n0.5,0,10\n1.5,20,10\n2.0,20,0\n")
    ref = CsvReference(str(path))
    at = np.rad2deg(ref.sample([0.0, 1.0, 1.75, 3.0]))
    np.testing.assert_allclose(at, [[0, 10], [10, 10], [20, 5], [20, 0]])
    np.testing.assert_allclose(
        np.rad2deg(ref.velocity([0.2, 1.0, 1.75, 3.0])), [[0, 0], [20, 0], [0, -20], [0, 0]]
    )
    assert ref.n_y == 2 and ref.segment_times(5.0).tolist() == [0.0]


def test_steps_are_unchanged_and_have_zero_velocity():
    ref = StepReference()
    assert segment_samples(ref, 40.0, 0.015).tolist() == ref.step_samples(0.015).tolist()
    assert not ref.velocity([0.0, 10.0]).any()


class Recorder(Controller):
    """Holds zero torque and records the previewed references."""

    preview = 3

    def __init__(self, velocities):
        self.reference_velocities = velocities
        self.seen = []

    def reset(self, x0, u0=None):
        self.seen = []

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        self.seen.append(np.array(ref))
        return Solution(u=np.zeros(2), params=params, cost=0.0, success=True)

    def commit(self, solution):
        return solution.u

    def model_params(self):
        return np.ones(2)


@pytest.mark.parametrize("velocities", [False, True])
def test_the_loop_previews_angles_and_velocities(velocities):
    plant, controller = RobotArm2DOF(), Recorder(velocities)
    ref = WaypointReference((0.0, 0.3), ((0.0, 0.0), (10.0, -10.0)))
    result = run_closed_loop(Rig(plant, controller, ref), 0.15)
    k = 7  # row i of the preview at sample k is r((k + i) dt), well inside the first move
    times = (k + np.arange(4)) * plant.dt
    expected = ref.sample(times)
    if velocities:
        expected = np.hstack([expected, ref.velocity(times)])
        assert np.abs(expected[:, 2:]).min() > 0.1  # moving
    np.testing.assert_allclose(controller.seen[k], expected, atol=1e-12)
    assert result.references.shape == (11, 2)  # angles only


def test_csv_reads_relative_to_the_config_folder(tmp_path):
    write_csv(tmp_path, "t,a,b\n0,1,2\n1,3,4\n", name="ref.csv")
    (tmp_path / "run.yaml").write_text("reference: {type: csv, file: ref.csv}\n")
    config = ExperimentConfig.from_yaml(tmp_path / "run.yaml")
    np.testing.assert_allclose(np.rad2deg(config.reference.sample(1.0)), [[3, 4]])
    assert config.to_dict()["reference"] == {"type": "csv", "file": "ref.csv"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (None, "reference.file: CSV file not found"),
        ("t,a,b\n0,1,2\n1,3\n", "line 3: expected 3 columns"),
        ("t,a,b\n0,1,2\n0,3,4\n", "strictly increasing"),
        ("t,a,b\n0,1,x\n", "not a number"),
        ("t\n0\n", "needs a header row"),
    ],
)
def test_bad_csv_files_name_the_key_and_the_file(tmp_path, text, message):
    if text is not None:
        write_csv(tmp_path, text, name="ref.csv")
    (tmp_path / "run.yaml").write_text("reference: {type: csv, file: ref.csv}\n")
    with pytest.raises(ConfigError, match=message) as info:
        ExperimentConfig.from_yaml(tmp_path / "run.yaml")
    assert info.value.path == "reference.file"
    assert "ref.csv" in str(info.value)


@pytest.mark.parametrize(
    ("reference", "message"),
    [
        ({"type": "waypoints", "times": [0, 2, 1], "angles_deg": [[0, 0]] * 3}, "reference.times"),
        ({"type": "waypoints", "times": [0, 1], "angles_deg": [[0, 0]]}, "reference.angles_deg"),
        ({"type": "waypoints", "profile": "cubic"}, "reference.profile"),
        ({"type": "sine", "amplitude_deg": [1, 2], "phase_deg": [0]}, "reference.phase_deg"),
        ({"type": "sine", "frequency_hz": [-1, 1]}, "reference.frequency_hz"),
        ({"type": "sine", "amplitude_deg": [1, 2, 3], "frequency_hz": [1] * 3,
          "offset_deg": [0] * 3, "phase_deg": [0] * 3}, "reference.amplitude_deg: the plant has 2"),
    ],
)  # fmt: skip
def test_bad_references_name_the_key(reference, message):
    from toolbox.experiment import assemble

    with pytest.raises(ConfigError, match=message):
        assemble(ExperimentConfig.from_dict({"reference": reference}))
