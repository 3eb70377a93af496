"""The study scripts of examples/ on short runs: they run and print their tables."""

import re
import runpy
import sys
from pathlib import Path

import pytest

from toolbox.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def run_script(name, args, monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "argv", [name, *args])
    runpy.run_path(str(ROOT / "examples" / name), run_name="__main__")
    return capsys.readouterr().out


def test_offset_free_study_prints_both_formulations_and_draws(tmp_path, monkeypatch, capsys):
    config = str(ROOT / "examples/configs/nominal_fault_sqp.yaml")
    args = [config, "--duration", "0.3", "--figures", str(tmp_path)]
    out = run_script("offset_free_study.py", args, monkeypatch, capsys)
    for offset in ("parallel_model", "disturbance_observer"):
        for case in ("fault", "no fault"):
            assert f"| nominal_fault_sqp {offset} {case} |" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "nominal_fault_sqp_fault.png",
        "nominal_fault_sqp_no_fault.png",
    ]


def test_delay_study_prints_the_three_cases(monkeypatch, capsys):
    args = ["--predictor", "analytic", "--optimizer", "sqp", "--duration", "0.3"]
    out = run_script("delay_study.py", args, monkeypatch, capsys)
    for key in ("adaptive", "nominal"):
        for case in ("no delay", "delay, planned for", "delay, not told"):
            assert f"| {key}, {case} |" in out


def test_trajectory_study_prints_both_controllers_and_draws(tmp_path, monkeypatch, capsys):
    out = run_script(
        "trajectory_study.py", ["--out", str(tmp_path), "--duration", "0.3"], monkeypatch, capsys
    )
    assert "nominal   after 8 s" in out and "adaptive  after 8 s" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "trajectories.png"]


def test_diagnosis_endurance_prints_the_false_alarms(monkeypatch, capsys):
    monkeypatch.setenv("FTNMPC_COMPILE", "0")  # no gcc in tests
    config = str(ROOT / "examples/configs/noise_ekf_sqp.yaml")
    out = run_script("diagnosis_endurance.py", [config, "--duration", "0.3"], monkeypatch, capsys)
    assert '"false_alarms_per_hour": 0.0' in out and '"simulated_s": 0.3' in out


def test_diagnosis_endurance_sets_dotted_keys_and_takes_a_diagnoser_mapping(monkeypatch, capsys):
    monkeypatch.setenv("FTNMPC_COMPILE", "0")
    config = str(ROOT / "examples/configs/noise_ekf_sqp.yaml")
    args = [config, "--duration", "0.3", "--diagnoser", "{type: momentum, test: cusum}"]
    args += ["--set", "plant.measurement.noise_std=[0.002, 0.002]"]
    out = run_script("diagnosis_endurance.py", args, monkeypatch, capsys)
    assert '"diagnoser": {"type": "momentum", "test": "cusum"}' in out
    assert '"set": {"plant.measurement.noise_std": [0.002, 0.002]}' in out


def test_diagnosis_endurance_names_a_bad_key(monkeypatch, capsys):
    config = str(ROOT / "examples/configs/noise_ekf_sqp.yaml")
    args = [config, "--duration", "0.3", "--set", "plant.measurement.nosie_std=1"]
    with pytest.raises(SystemExit, match="nosie_std"):
        run_script("diagnosis_endurance.py", args, monkeypatch, capsys)
    args = [config, "--duration", "0.3", "--diagnoser", "{type: momentum"]
    with pytest.raises(SystemExit, match="--diagnoser: not a YAML value"):
        run_script("diagnosis_endurance.py", args, monkeypatch, capsys)


SINE = {
    "type": "sine", "amplitude_deg": [10.0, 5.0], "frequency_hz": [0.5, 0.3],
    "offset_deg": [0.0, 0.0], "phase_deg": [0.0, 0.0],
}  # fmt: skip


def test_diagnosis_endurance_repeats_the_steps_or_keeps_the_reference_as_is(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    from diagnosis_endurance import endurance_config

    config = str(ROOT / "examples/configs/noise_ekf_sqp.yaml")
    steps = endurance_config(config, 35.0, "momentum")
    assert steps.reference.times == (0.0, 10.0, 20.0, 30.0) and steps.faults == ()
    sine = endurance_config(config, 35.0, "momentum", overrides={"reference": SINE}, steps=False)
    assert sine.reference.amplitude_deg == (10.0, 5.0) and sine.duration == 35.0
    (wrapper,) = sine.to_dict()["controller"]["wrappers"]
    assert wrapper["actuators"] == [0, 1] and wrapper["diagnoser"] == "momentum"
    with pytest.raises(ConfigError, match="reference.angles_deg"):
        endurance_config(config, 35.0, "momentum", overrides={"reference": SINE})


def test_diagnosis_table_scores_saved_runs(tmp_path, monkeypatch, capsys):
    import json

    from toolbox.config import ExperimentConfig
    from toolbox.experiment import run_experiment

    monkeypatch.setenv("FTNMPC_COMPILE", "0")
    data = ExperimentConfig.from_yaml(ROOT / "examples/configs/nominal_fault_sqp.yaml").to_dict()
    data.update(duration=0.9, faults=[{"actuator": 0, "gain": 0.5, "start_time": 0.3}])
    for variant, wrappers in (
        ("nominal", []),
        ("momentum", [{"type": "adaptive", "diagnoser": "momentum"}]),
    ):
        data["controller"]["wrappers"] = wrappers
        run = tmp_path / "runs" / variant
        run.mkdir(parents=True)
        run_experiment(ExperimentConfig.from_dict(data)).save(run / "result")
        scenario = {"faults.0.gain": 0.5}
        (run / "run.json").write_text(json.dumps({"variant": variant, "scenario": scenario}))
    out = run_script("diagnosis_table.py", [str(tmp_path)], monkeypatch, capsys)
    assert "| momentum | 1 |" in out and "| nominal | 1 |" in out


def test_adaptive_params_table_reads_the_summary(tmp_path, monkeypatch, capsys):
    """Rates with their intervals, the delay, and the paired chi difference from the first
    variant (none for the first itself)."""
    import json

    def rates(value, low, high):
        return {"n": 16, "rate": value, "ci95": [low, high]}

    def variant(delay, chi):
        return {
            "chi_sum": {"median": chi},
            "diagnosis": {
                "isolated": rates(0.5625, 0.3125, 0.8125),
                "detected": rates(0.875, 0.6875, 1.0),
                "identified_1s": rates(0.3125, 0.125, 0.5625),
                "false_alarm_runs": rates(0.0, 0.0, 0.0),
                "detection_delay_s": {"n": 14, "n_none": 2, "median": delay},
            },
        }

    summary = {
        "variants": {"paper": variant(1.117, 7.998), "dg0.05": variant(None, 8.083)},
        "comparisons": [
            {"a": "dg0.05", "b": "paper", "median_difference": -0.00516, "ci95": [-0.0252, 0.0045]}
        ],
    }
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    out = run_script("adaptive_params_table.py", [str(tmp_path)], monkeypatch, capsys)
    lines = out.splitlines()
    assert lines[0].endswith("| chi - paper: median [95 % CI] |")
    assert lines[2] == (
        "| paper | 56% [31, 81] | 88% [69, 100] | 31% [12, 56] | 0% [0, 0] | 1.12 (2 undetected)"
        " | 7.998 | - |"
    )
    assert lines[3].endswith("| - (2 undetected) | 8.083 | -0.0052 [-0.0252, +0.0045] |")


def test_sensor_fault_table_scores_the_campaign_metrics(tmp_path, monkeypatch, capsys):
    import json

    def ftc(sensor, detected, delay, isolated, false_alarms, false_sensor):
        fault = {"sensor": sensor, "actuator": None, "detected": detected}
        fault["detection_delay_s"] = delay
        return {
            "per_fault": [fault],
            "isolated": isolated,
            "false_alarms": false_alarms,
            "false_sensor_alarms": false_sensor,
        }

    runs = {
        "a": ("sensor", ftc(0, True, 0.2, True, 0, 0)),
        "b": ("sensor", ftc(1, False, None, False, 1, 1)),
        "c": ("momentum", ftc(1, False, None, False, 2, 0)),
    }
    for name, (variant, metrics) in runs.items():
        run = tmp_path / "bias" / "runs" / name
        run.mkdir(parents=True)
        (run / "run.json").write_text(json.dumps({"variant": variant}))
        (run / "metrics.json").write_text(json.dumps({"ftc": metrics}))
    out = run_script("sensor_fault_table.py", [str(tmp_path / "bias")], monkeypatch, capsys)
    assert "| bias | sensor | 2 | 1/2 [" in out and "| 0.200 (0.200 to 0.200) |" in out
    assert "| bias | momentum | 1 | 0/1 [0%, 0%] | - | 0/1 [0%, 0%] | 1/1 [100%, 100%] |" in out


def test_tutorial_goes_from_the_urdf_to_a_campaign_summary(tmp_path, monkeypatch, capsys):
    out = run_script("tutorial.py", ["--quick", "--out", str(tmp_path)], monkeypatch, capsys)
    assert "by hand: [44.145 14.715]" in out  # the URDF's holding torque, by hand
    for controller in ("Robust<NMPC(AnalyticPredictor, sqp)>", "Adaptive<NMPC("):
        assert controller in out
    assert "8 runs" in out and "Runs: 8 total, 8 done, 0 failed." in out
    campaign = tmp_path / "campaign"
    assert {"chi_box.png", "chi_heat.png"} <= {p.name for p in campaign.glob("*.png")}
    assert len(list((campaign / "runs").iterdir())) == 8


def test_the_tutorial_page_shows_every_section_of_the_script_in_order():
    script = (ROOT / "examples/tutorial.py").read_text()
    page = (ROOT / "docs/tutorial.md").read_text()
    sections = re.findall(r"^# --8<-- \[start:(\w+)\]$", script, re.M)
    assert sections == re.findall(r"^# --8<-- \[end:(\w+)\]$", script, re.M)
    shown = re.findall(r'^--8<-- "examples/tutorial.py:(\w+)"$', page, re.M)
    assert shown == sections and len(sections) == 8


def test_joint_lock_study_prints_both_controllers_and_draws(tmp_path, monkeypatch, capsys):
    import json

    monkeypatch.setenv("FTNMPC_COMPILE", "0")
    config = str(ROOT / "examples/configs/arm2dof_circle_lock.yaml")
    args = [config, "--joints", "1", "--duration", "1.2", "--out", str(tmp_path)]
    out = run_script("joint_lock_study.py", args, monkeypatch, capsys)
    assert "| 1 | nominal |" in out and "| 1 | lock_aware |" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "joint_lock.png",
        "results.md",
        "rows.json",
    ]
    rows = {r["controller"]: r for r in json.loads((tmp_path / "rows.json").read_text())}
    assert rows["lock_aware"]["detection_s"] <= 0.1 and rows["nominal"]["detection_s"] is None
    # no controller tracks closer than the nearest reachable path
    assert rows["lock_aware"]["after_rms_mm"] >= rows["lock_aware"]["reachable_rms_mm"] - 1.0
