"""An end-effector reference through a lock, from a config: nominal against lock-aware."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.experiment import assemble, run_closed_loop, run_experiment


def config(aware: bool) -> ExperimentConfig:
    controller = {
        "predictor": "analytic",
        "analytic": {"lock_mask": True},
        "optimizer": "sqp",
        "sqp": {"compile": False},
        "nmpc": {
            "horizon": 10,
            "control_horizon": 3,
            "prediction_start": "measured",
            "offset_correction": False,
        },
    }
    if aware:
        controller["wrappers"] = [{"type": "adaptive", "diagnoser": "lock"}]
    return ExperimentConfig.from_dict(
        {
            "name": "lock_aware" if aware else "nominal",
            "duration": 1.2,
            "plant": {"initial_state": [0.4, 0.6, 0.0, 0.0]},
            "reference": {
                "type": "cartesian",
                "frame": "tip",
                "times": [0.1, 1.1],
                "positions_m": [[0.369, 0.0, -0.438], [0.42, 0.0, -0.40]],
            },
            "faults": [{"type": "lock", "joint": 1, "start_time": 0.4}],
            "controller": controller,
        }
    )


@pytest.fixture(scope="module")
def runs():
    return {aware: run_experiment(config(aware)) for aware in (False, True)}


def test_the_run_keeps_the_tool_signals_and_the_rest_posture(runs):
    result = runs[True]
    n = len(result.time)
    assert result.tool_references.shape == (n, 3) and result.tool_positions.shape == (n, 3)
    # references: the rest posture, the initial angles without rest_deg
    np.testing.assert_allclose(result.references, np.tile([0.4, 0.6], (n, 1)))
    assert result.metrics()["tool"]["before"]["rms_mm"] < 2.0


def test_the_lock_is_found_on_its_joint_and_the_aware_plan_tracks_closer(runs):
    aware, nominal = runs[True], runs[False]
    assert [e["joint"] for e in aware.events if e["type"] == "joint_lock"] == [1]
    ftc = aware.metrics()["ftc"]
    assert ftc["isolated"] and ftc["per_fault"][0]["detection_delay_s"] <= 0.1
    after = {k: r.metrics()["tool"]["after"]["rms_mm"] for k, r in runs.items()}
    assert after[True] < after[False]
    assert nominal.metrics()["ftc"]["missed_detections"] == 1


def test_the_locked_joint_stays_where_it_came_to_rest(runs):
    result = runs[True]
    rest = result.time >= 0.4 + 0.05 + 1e-9
    held = result.states[rest, 1]
    assert np.ptp(held) <= 1e-9 and np.all(result.states[rest, 3] == 0.0)


def test_a_rest_posture_that_does_not_fit_is_refused():
    data = config(True).to_dict()
    data["reference"]["rest_deg"] = [10.0, 20.0, 30.0]
    with pytest.raises(ConfigError, match="reference.rest_deg"):
        assemble(ExperimentConfig.from_dict(data))


def test_an_unknown_frame_names_the_key_and_the_frames():
    data = config(False).to_dict()
    data["reference"]["frame"] = "hand"
    with pytest.raises(ConfigError, match=r"reference.frame.*elbow, tip"):
        run_closed_loop(assemble(ExperimentConfig.from_dict(data)), 0.1)


def test_a_robust_wrapper_with_lock_scenarios_assembles_from_a_config():
    data = config(False).to_dict()
    data["controller"]["wrappers"] = [{"type": "robust", "scenarios": [[1.0, 1.0]], "locks": [1]}]
    rig = assemble(ExperimentConfig.from_dict(data))
    np.testing.assert_array_equal(rig.controller.scenarios, [[1, 1, 1, 1], [1, 1, 1, 0]])
    data["controller"]["wrappers"][0]["locks"] = [1, 1]
    with pytest.raises(ConfigError, match="locks"):
        ExperimentConfig.from_dict(data)


def test_a_run_folder_of_a_tool_path_has_the_tool_figure(runs, tmp_path):
    from toolbox.runs import write_run

    write_run(tmp_path / "run", config(True), runs[True])
    assert {"trajectories.png", "tool.png", "metrics.json"} <= {
        p.name for p in (tmp_path / "run").iterdir()
    }
    write_run(tmp_path / "steps", ExperimentConfig(), runs[True].__class__.load(
        runs[True].save(tmp_path / "copy")
    ))  # fmt: skip
    assert (tmp_path / "steps" / "tool.png").exists()  # the figures follow the result
