"""Actuator faults: what the plant delivers before, at and after onset, config loading, to_iosys."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox.cli import main
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError, to_dict
from toolbox.experiment import build_plant
from toolbox.models import (
    ActuatorFault,
    BiasFault,
    DriftFault,
    FloatFault,
    RobotArm2DOF,
    StuckFault,
    actuator_gains,
    delivered_torques,
)

DT = 0.015
ONSET = 3 * DT  # the fault acts from sample 3 on
COMMANDS = np.array([[10.0 + 3 * k, -4.0 + k] for k in range(8)])  # N m, changes every sample


def delivered_sequence(faults, commands=COMMANDS, x0=(0.3, -0.2, 0.0, 0.0)):
    """Torques the faulty plant delivered, recovered by replaying them on a healthy plant."""
    faulty, healthy = RobotArm2DOF(dt=DT, faults=faults), RobotArm2DOF(dt=DT)
    faulty.reset(np.array(x0))
    healthy.reset(np.array(x0))
    delivered = []
    for u in commands:
        d = faulty.delivered_torque(u)
        np.testing.assert_array_equal(faulty.step(u), healthy.step(d))
        delivered.append(d)
    return np.array(delivered)


def expected(column0):
    """Commands with actuator 0 replaced by ``column0``, per sample."""
    out = COMMANDS.copy()
    out[:, 0] = column0
    return out


def test_loss_scales_the_torque_from_onset_until_end_time():
    got = delivered_sequence([ActuatorFault(0, 0.5, ONSET, end_time=6 * DT)])
    gain = np.array([1, 1, 1, 0.5, 0.5, 0.5, 1, 1])
    np.testing.assert_array_equal(got, expected(gain * COMMANDS[:, 0]))


def test_drift_ramps_the_effectiveness_linearly_to_its_gain():
    fault = DriftFault(0, gain=0.4, start_time=ONSET, duration=4 * DT)
    got = delivered_sequence([fault])
    ramp = np.clip((np.arange(8) * DT - ONSET) / (4 * DT), 0, 1)
    np.testing.assert_allclose(got, expected((1 - 0.6 * ramp) * COMMANDS[:, 0]), rtol=1e-12)
    assert fault.factor(ONSET + 2 * DT) == pytest.approx(0.7)
    assert fault.factor(100.0) == pytest.approx(0.4)


def test_stuck_holds_the_torque_delivered_before_onset_while_the_command_changes():
    got = delivered_sequence([StuckFault(0, start_time=ONSET)])
    held = COMMANDS[2, 0]  # the torque of the last sample before onset
    np.testing.assert_array_equal(got, expected([*COMMANDS[:3, 0], *[held] * 5]))
    np.testing.assert_array_equal(got[:, 1], COMMANDS[:, 1])


def test_stuck_is_released_at_end_time_and_holds_a_faulty_torque():
    # after a 50 % loss, the stuck actuator holds the halved torque; released at end_time
    faults = [ActuatorFault(0, 0.5, 0.0), StuckFault(0, start_time=ONSET, end_time=5 * DT)]
    got = delivered_sequence(faults)
    half = 0.5 * COMMANDS[:, 0]
    np.testing.assert_array_equal(got[:, 0], [*half[:3], half[2], half[2], *half[5:]])


def test_delivered_torques_replays_a_run_as_the_plant_applied_it():
    faults = [BiasFault(1, 2.0, 2 * DT), StuckFault(0, ONSET), ActuatorFault(0, 0.5, 5 * DT)]
    time = np.arange(len(COMMANDS)) * DT
    np.testing.assert_array_equal(
        delivered_torques(faults, time, COMMANDS), delivered_sequence(faults)
    )


def test_stuck_memory_is_cleared_by_reset():
    plant = RobotArm2DOF(dt=DT, faults=[StuckFault(1, start_time=ONSET)])
    for u in COMMANDS[:5]:
        plant.step(u)
    assert plant.held_torques().tolist() == [COMMANDS[2, 1]]
    plant.reset()
    assert plant.held_torques().tolist() == [0.0]
    # a fault at t = 0 holds what was delivered before the run: nothing
    at_start = RobotArm2DOF(dt=DT, faults=[StuckFault(1, start_time=0.0)])
    assert at_start.delivered_torque(COMMANDS[0]).tolist() == [COMMANDS[0, 0], 0.0]


def test_float_delivers_no_torque():
    got = delivered_sequence([FloatFault(0, start_time=ONSET)])
    np.testing.assert_array_equal(got, expected([*COMMANDS[:3, 0], 0, 0, 0, 0, 0]))


def test_bias_adds_a_torque_until_end_time():
    got = delivered_sequence([BiasFault(0, torque=-7.5, start_time=ONSET, end_time=5 * DT)])
    offset = np.array([0, 0, 0, -7.5, -7.5, 0, 0, 0])
    np.testing.assert_array_equal(got, expected(COMMANDS[:, 0] + offset))


def test_true_effectiveness_of_every_type():
    faults = {
        "loss": ActuatorFault(1, 0.3, 1.0, end_time=2.0),
        "drift": DriftFault(1, 0.5, 1.0, duration=2.0),
        "stuck": StuckFault(1, 1.0),
        "float": FloatFault(1, 1.0),
        "bias": BiasFault(1, 5.0, 1.0),
    }
    during = {"loss": 0.3, "drift": 0.75, "stuck": 0.0, "float": 0.0, "bias": 1.0}
    for name, fault in faults.items():
        assert actuator_gains([fault], 0.99, 2).tolist() == [1.0, 1.0], name
        assert actuator_gains([fault], 2.0 - 1e-6, 2)[1] == pytest.approx(during[name], abs=1e-5)
    assert actuator_gains([faults["loss"]], 2.0, 2).tolist() == [1.0, 1.0]  # ended
    plant = RobotArm2DOF(faults=[faults["stuck"], ActuatorFault(0, 0.5, 0.0)])
    assert plant.actuator_gains(1.5).tolist() == [0.5, 0.0]


def test_effectiveness_is_one_per_actuator_with_the_faulty_one_scaled():
    from toolbox.models.faults import actuator_gains

    fault = ActuatorFault(1, 0.3, 1.0)
    assert actuator_gains([fault], 0.5, 3).tolist() == [1.0, 1.0, 1.0]  # before onset
    assert actuator_gains([fault], 1.5, 3).tolist() == [1.0, 0.3, 1.0]


def test_delivered_torques_of_integer_commands_keep_their_fractions():
    delivered = delivered_torques([ActuatorFault(0, 0.5, 0.0)], [0.0, 0.1], [[3, 1], [5, -1]])
    assert delivered.tolist() == [[1.5, 1.0], [2.5, -1.0]]


def test_bad_fault_values_are_named_in_the_error():
    with pytest.raises(ValueError, match="torque must be finite"):
        BiasFault(0, float("nan"), 1.0)
    with pytest.raises(ValueError, match="gain must be >= 0, got -0.5"):
        DriftFault(0, -0.5, 1.0)
    with pytest.raises(ValueError, match="gain must be >= 0, got -0.5"):
        ActuatorFault(0, -0.5, 1.0)
    for actuator in (True, 1.0, -1):
        with pytest.raises(ValueError, match=f"actuator must be an integer >= 0, got {actuator}"):
            FloatFault(actuator, 1.0)
    with pytest.raises(ValueError, match="start_time must be >= 0 s, got -1.0"):
        FloatFault(0, -1.0)
    with pytest.raises(ValueError, match=r"end_time must be > start_time \(1.0 s\) or null"):
        FloatFault(0, 1.0, end_time=1.0)  # a fault that never acts


def test_two_faults_on_one_actuator_multiply_its_effectiveness():
    faults = [ActuatorFault(0, 0.5, 1.0), DriftFault(0, 0.6, 0.0, duration=1.0)]
    assert actuator_gains(faults, 2.0, 2).tolist() == pytest.approx([0.3, 1.0])


@pytest.mark.parametrize(
    "entry, cls",
    [
        ({"gain": 0.5, "start_time": 8.0}, ActuatorFault),
        ({"type": "loss", "gain": 0.5, "start_time": 8.0, "end_time": 9.0}, ActuatorFault),
        ({"type": "drift", "gain": 0.2, "start_time": 1.0, "duration": 5.0}, DriftFault),
        ({"type": "stuck", "start_time": 1.0}, StuckFault),
        ({"type": "float", "start_time": 1.0, "end_time": 2.0}, FloatFault),
        ({"type": "bias", "torque": -3.0, "start_time": 1.0}, BiasFault),
    ],
)
def test_config_loads_each_type_and_round_trips(entry, cls):
    config = ExperimentConfig.from_dict({"faults": [{"actuator": 1, **entry}]})
    (fault,) = config.faults
    assert type(fault) is cls and fault.actuator == 1
    dumped = config.to_dict()["faults"][0]
    assert dumped == {"type": entry.get("type", "loss"), "actuator": 1, **entry}
    assert ExperimentConfig.from_dict(config.to_dict()) == config
    assert build_plant(config.plant, config.faults).actuator_gains(0.0).tolist() == [1.0, 1.0]


def test_config_errors_name_the_key():
    with pytest.raises(
        ConfigError,
        match=r"faults\[0\].type: unknown fault 'jam'; registered: "
        r"bias, drift, float, lock, loss, sensor_bias, sensor_drift, stuck",
    ):
        ExperimentConfig.from_dict({"faults": [{"type": "jam"}]})
    with pytest.raises(ConfigError, match=r"faults\[0\]: duration must be > 0 s"):
        ExperimentConfig.from_dict({"faults": [{"type": "drift", "duration": 0.0}]})
    with pytest.raises(ConfigError, match=r"faults\[0\]: end_time must be > start_time"):
        ExperimentConfig.from_dict({"faults": [{"type": "float", "start_time": 2, "end_time": 1}]})
    with pytest.raises(ConfigError, match=r"faults\[0\].gain: unknown key"):
        ExperimentConfig.from_dict({"faults": [{"type": "stuck", "gain": 0.5}]})
    for kind in ("loss", "drift", "stuck", "float", "bias"):
        config = ExperimentConfig.from_dict({"faults": [{}, {"type": kind, "actuator": 2}]})
        with pytest.raises(ConfigError, match=r"faults\[1\].actuator: the plant has 2 inputs"):
            build_plant(config.plant, config.faults, config.base_dir)


def test_cli_exits_2_on_a_bad_fault_index(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("faults: [{type: bias, actuator: 5, torque: 1.0}]\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "faults[0].actuator" in capsys.readouterr().err


def test_a_permanent_fault_dumps_without_end_time():
    assert to_dict(ActuatorFault(0, 0.5, 8.0)) == {"actuator": 0, "gain": 0.5, "start_time": 8.0}
    assert to_dict(StuckFault(1, 2.0, 3.0)) == {"actuator": 1, "start_time": 2.0, "end_time": 3.0}


# -- python-control ------------------------------------------------------------


def zoh_response(sys, x0, commands, dt, t0=0.0):
    """input_output_response one held sample at a time (exact zero-order hold) from t0."""
    import control

    x, states = np.asarray(x0, float), [np.asarray(x0, float)]
    for k, u in enumerate(commands):
        t = t0 + np.array([k * dt, (k + 1) * dt])
        resp = control.input_output_response(
            sys,
            t,
            np.column_stack([u, u]),
            x,
            solve_ivp_method="DOP853",
            solve_ivp_kwargs={"rtol": 1e-12, "atol": 1e-12},
        )
        x = resp.states[:, -1]
        states.append(x)
    return np.array(states)


def test_to_iosys_names_its_signals():
    sys = RobotArm2DOF(dt=DT).to_iosys()
    assert sys.state_labels == ["th1", "th2", "dth1", "dth2"]
    assert sys.input_labels == ["tau1", "tau2"] and sys.output_labels == ["th1", "th2"]
    assert sys.isctime() and sys.name == "RobotArm2DOF"


@pytest.mark.parametrize(
    "fault",
    [ActuatorFault(0, 0.5, ONSET, 6 * DT), FloatFault(1, ONSET), BiasFault(0, 8.0, ONSET), None],
    ids=["loss", "float", "bias", "healthy"],
)
def test_to_iosys_agrees_with_the_sampled_plant_on_a_zoh_input(fault):
    plant = RobotArm2DOF(dt=DT, faults=[] if fault is None else [fault], n_substeps=40)
    x0 = np.array([0.3, -0.2, 0.1, 0.0])
    plant.reset(x0)
    sampled = np.array([x0, *[plant.step(u) for u in COMMANDS]])
    continuous = zoh_response(plant.to_iosys(), x0, COMMANDS, DT)
    np.testing.assert_allclose(continuous, sampled, atol=1e-6)


def test_to_iosys_stuck_actuator_holds_the_plants_torque():
    plant = RobotArm2DOF(dt=DT, faults=[StuckFault(0, ONSET)], n_substeps=40)
    x0 = np.array([0.3, -0.2, 0.1, 0.0])
    plant.reset(x0)
    sampled = [plant.step(u) for u in COMMANDS[:4]]  # past onset: the plant holds COMMANDS[2, 0]
    sys = plant.to_iosys()
    assert sys.params["held"].tolist() == [COMMANDS[2, 0]]
    rest = [plant.step(u) for u in COMMANDS[4:]]
    continuous = zoh_response(sys, sampled[-1], COMMANDS[4:], DT, t0=4 * DT)
    np.testing.assert_allclose(continuous[1:], rest, atol=1e-6)
    other = COMMANDS[4:].copy()
    other[:, 0] = -50.0  # the stuck actuator ignores its command
    np.testing.assert_allclose(zoh_response(sys, sampled[-1], other, DT, 4 * DT), continuous)


def test_to_iosys_drift_ramps_continuously():
    fault = DriftFault(0, 0.5, start_time=1.0, duration=2.0)
    plant = RobotArm2DOF(dt=DT, faults=[fault])
    sys = plant.to_iosys()
    x, u = np.array([0.3, -0.2, 0.1, 0.0]), np.array([20.0, 5.0])
    for t in (0.5, 1.5, 2.2, 4.0):
        want = plant.rhs(x, np.array([fault.factor(t) * 20.0, 5.0]))
        np.testing.assert_allclose(sys.dynamics(t, x, u), want, rtol=1e-12)


EXAMPLES = sorted((Path(__file__).parents[2] / "examples" / "configs" / "faults").glob("*.yaml"))


def test_an_example_config_per_actuator_fault_type():
    assert [p.stem for p in EXAMPLES] == ["bias", "drift", "float", "loss", "stuck"]
    for path in EXAMPLES:
        config = ExperimentConfig.from_yaml(path)
        (fault,) = config.faults
        assert config.to_dict()["faults"][0]["type"] == path.stem
        assert build_plant(config.plant, config.faults, config.base_dir).n_u > fault.actuator


# -- properties over random faults and times (hypothesis) --
finite = {"allow_nan": False, "allow_infinity": False}
unit_gain = st.floats(0.0, 1.0, **finite)
when = st.floats(0.0, 50.0, **finite)


@settings(max_examples=200, deadline=None)
@given(
    kind=st.sampled_from(["loss", "drift", "stuck", "float", "bias"]),
    gain=unit_gain,
    start=when,
    duration=st.floats(1e-3, 20.0, **finite),
    times=st.lists(st.floats(0.0, 100.0, **finite), min_size=1, max_size=20),
)
def test_effectiveness_stays_within_0_and_1(kind, gain, start, duration, times):
    fault = {
        "loss": lambda: ActuatorFault(0, gain, start),
        "drift": lambda: DriftFault(0, gain, start, duration),
        "stuck": lambda: StuckFault(0, start),
        "float": lambda: FloatFault(0, start),
        "bias": lambda: BiasFault(1, 5.0, start),
    }[kind]()
    for t in times:
        g = actuator_gains([fault], t, 2)
        assert np.all((0.0 <= g) & (g <= 1.0)), (t, g)


@settings(max_examples=200, deadline=None)
@given(
    gain=st.floats(0.0, 2.0, **finite),
    start=when,
    duration=st.floats(1e-3, 20.0, **finite),
    times=st.lists(st.floats(0.0, 100.0, **finite), min_size=2, max_size=30),
)
def test_drift_effectiveness_moves_monotonically_from_1_to_its_gain(gain, start, duration, times):
    """Over time a drift's effectiveness only moves from 1 towards ``gain``: it never
    overshoots either end, and never comes back."""
    fault = DriftFault(0, gain, start, duration)
    factors = np.array([fault.factor(t) for t in sorted(times)])
    lo, hi = min(1.0, gain), max(1.0, gain)
    assert np.all((lo - 1e-12 <= factors) & (factors <= hi + 1e-12))
    steps = np.diff(factors) * np.sign(gain - 1.0)  # >= 0 when moving towards gain
    assert np.all(steps >= -1e-12), factors
    assert fault.factor(start + duration) == pytest.approx(gain, abs=1e-9)  # t - start rounds
