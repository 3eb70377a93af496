"""End-effector and joint-limit metrics on hand-made runs with known answers."""

import json

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.ftc import tool_metrics
from toolbox.metrics import MetricsSettings, joint_limit_margins
from toolbox.result import Result, RunFacts

DT = 0.1
N = 20  # 2 s
#: error (mm) per sample: 2 mm before the onset at 1.0 s (sample 10), then a transient
#: back into the 5 mm band, the last sample outside at 1.2 s
ERROR_MM = np.array([2.0] * 10 + [20.0, 10.0, 6.0, 3.0, 3.0, 4.9] + [3.0] * 5)
DIRECTION = np.array([0.6, 0.0, -0.8])  # unit: the error is the Euclidean norm


def make_result(error_mm=ERROR_MM, faults=(), limits=None, angles_deg=None):
    time = np.arange(N + 1) * DT
    references = np.column_stack([0.4 + 0.1 * time, np.zeros(N + 1), -0.3 + 0 * time])
    positions = references - 1e-3 * np.outer(error_mm, DIRECTION)
    states = np.zeros((N + 1, 4))
    if angles_deg is not None:
        states[:, :2] = np.deg2rad(angles_deg)
    return Result(
        time=time,
        states=states,
        inputs=np.zeros((N, 2)),
        references=np.zeros((N + 1, 2)),
        actuator_gains=np.ones((N, 2)),
        stats={"step_time": np.full(N, 1e-3)},
        facts=RunFacts(
            name="made",
            dt=DT,
            labels={"outputs": ["th1", "th2"], "states": [], "inputs": ["tau1", "tau2"]},
            output_index=(0, 1),
            step_samples=(0,),
            chi_shift=0,
            faults=ExperimentConfig.from_dict({"faults": list(faults)}).faults,
            position_limits=limits,
        ),
        tool_references=references,
        tool_positions=positions,
    )


LOSS = {"type": "loss", "actuator": 0, "start_time": 1.0}


def test_tool_errors_before_and_after_the_onset_and_the_recovery():
    tool = make_result(faults=[LOSS]).metrics()["tool"]
    after = np.array([20.0, 10.0, 6.0, 3.0, 3.0, 4.9] + [3.0] * 5)  # samples 10..20
    assert tool["before"] == pytest.approx({"rms_mm": 2.0, "max_mm": 2.0})
    assert tool["after"]["rms_mm"] == pytest.approx(np.sqrt(np.mean(after**2)))
    assert tool["after"]["rms_mm"] == pytest.approx(np.sqrt(623.01 / 11))
    assert tool["after"]["max_mm"] == pytest.approx(20.0)
    assert tool["rms_mm"] == pytest.approx(np.sqrt((10 * 4 + 623.01) / 21))
    assert tool["max_mm"] == pytest.approx(20.0)
    # the last sample outside 5 mm is at 1.2 s: inside from 1.3 s on
    assert tool["recovery_s"] == pytest.approx(0.3)
    assert tool["onset_s"] == 1.0 and tool["band_mm"] == 5.0


def test_an_onset_between_samples_counts_from_the_next_sample():
    tool = make_result(faults=[{**LOSS, "start_time": 0.95}]).metrics()["tool"]
    assert tool["before"] == pytest.approx({"rms_mm": 2.0, "max_mm": 2.0})
    assert tool["after"]["max_mm"] == pytest.approx(20.0)
    assert tool["recovery_s"] == pytest.approx(1.3 - 0.95)


def test_an_onset_at_a_sample_computed_with_rounding_starts_there():
    """0.165 s is sample 11 at 0.015 s, whose time is 11 * 0.015 = 0.16499999999999998 s."""
    time = np.arange(N + 1) * 0.015
    error = np.where(np.arange(N + 1) >= 11, 9.0, 1.0)
    zeros = np.zeros((N + 1, 3))
    tool = tool_metrics(time, zeros, np.outer(1e-3 * error, DIRECTION), 0.165, band_mm=5.0)
    assert tool["before"] == pytest.approx({"rms_mm": 1.0, "max_mm": 1.0})
    assert tool["after"] == pytest.approx({"rms_mm": 9.0, "max_mm": 9.0})
    assert tool["recovery_s"] is None  # outside the band at the end


def test_the_first_onset_of_any_fault_type_counts_and_the_band_is_a_setting():
    faults = [{**LOSS, "start_time": 1.5}, {"type": "bias", "actuator": 1, "start_time": 1.0}]
    result = make_result(faults=faults)
    result.facts.tool_band_mm = 15.0
    tool = result.metrics()["tool"]
    assert tool["onset_s"] == 1.0 and tool["before"]["max_mm"] == pytest.approx(2.0)
    assert tool["recovery_s"] == pytest.approx(0.1)  # 10 mm at 1.1 s is inside 15 mm
    assert MetricsSettings().tool_band_mm == 5.0
    assert MetricsSettings(tool_band_mm=0.5).tool_band_mm == 0.5  # below 1 mm is a band too
    with pytest.raises(ValueError, match=r"^tool_band_mm: must be > 0 mm, got 0.0$"):
        MetricsSettings(tool_band_mm=0.0)


def test_a_run_that_never_leaves_the_band_recovers_at_once_and_one_without_faults_has_no_split():
    assert make_result(np.full(N + 1, 1.0), [LOSS]).metrics()["tool"]["recovery_s"] == 0.0
    tool = make_result().metrics()["tool"]
    assert tool["onset_s"] is None and tool["before"] is None and tool["after"] is None
    assert tool["recovery_s"] is None and tool["max_mm"] == pytest.approx(20.0)
    late = make_result(faults=[{**LOSS, "start_time": 5.0}]).metrics()["tool"]
    assert late["after"] is None and late["recovery_s"] is None
    assert late["before"]["max_mm"] == pytest.approx(20.0)


def test_a_run_without_tool_signals_has_no_tool_metrics():
    result = make_result()
    result.tool_references = result.tool_positions = None
    assert result.metrics()["tool"] is None


def test_joint_limit_margins_per_joint_and_the_worst():
    angles = np.zeros((N + 1, 2))
    angles[:, 0] = np.linspace(-5.0, 15.0, N + 1)  # limits [-10, 20]: nearest 5 deg
    angles[:, 1] = np.linspace(0.0, 32.0, N + 1)  # limits [-90, 30]: passed by 2 deg
    limits = {"lower_deg": [-10.0, -90.0], "upper_deg": [20.0, 30.0]}
    margins = make_result(limits=limits, angles_deg=angles).metrics()["joint_limits"]
    assert margins["margin_deg"] == pytest.approx({"th1": 5.0, "th2": -2.0})
    assert margins["worst_joint"] == "th2" and margins["worst_margin_deg"] == pytest.approx(-2.0)
    # one-sided and missing limits
    one_sided = {"lower_deg": [None, -1.0], "upper_deg": [None, None]}
    margins = joint_limit_margins(np.deg2rad(angles), one_sided, ["a", "b"])
    assert margins["margin_deg"] == {"a": None, "b": pytest.approx(1.0)}
    assert margins["worst_joint"] == "b"
    assert joint_limit_margins(angles, None, ["a", "b"]) is None
    assert make_result().metrics()["joint_limits"] is None


def test_tool_signals_save_and_load_and_older_files_without_them_still_load(tmp_path):
    result = make_result(faults=[LOSS], limits={"lower_deg": [-1, -1], "upper_deg": [1, 1]})
    loaded = Result.load(result.save(tmp_path / "tool"))
    np.testing.assert_array_equal(loaded.tool_references, result.tool_references)
    np.testing.assert_array_equal(loaded.tool_positions, result.tool_positions)
    assert loaded.facts.position_limits == result.facts.position_limits
    assert loaded.metrics()["tool"] == result.metrics()["tool"]
    # a file written without tool signals and without the newer facts
    result.tool_references = result.tool_positions = None
    path = result.save(tmp_path / "old")
    with np.load(path) as data:
        assert "tool_positions" not in data.files
    info = json.loads(path.with_suffix(".json").read_text())
    for key in ("position_limits", "tool_band_mm"):
        del info["facts"][key]
    path.with_suffix(".json").write_text(json.dumps(info))
    old = Result.load(path)
    assert old.tool_references is None and old.tool_positions is None
    assert old.metrics()["tool"] is None and old.facts.tool_band_mm == 5.0
