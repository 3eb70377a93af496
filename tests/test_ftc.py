"""FTC metrics on hand-made trajectories with known answers."""

import json

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.ftc import GAIN_BAND, recovery_after, tool_metrics
from toolbox.ftc import ftc_metrics as ftc_of_faults
from toolbox.result import Result, RunFacts

DT = 0.1
N = 100  # 10 s; reference steps at 0 and 5 s, no shift: intervals [0, 51) and [51, 101)


def make_result(deviation_deg, faults, alarms=(), gain_hat=None, gains=None, pre_error=0.0):
    """A run whose th1 error is ``deviation_deg`` (n + 1,) deg; th2 error ``pre_error`` rad."""
    time = np.arange(N + 1) * DT
    references = np.zeros((N + 1, 2))
    references[50:] = 0.5
    errors = np.column_stack([np.deg2rad(deviation_deg), np.full(N + 1, pre_error)])
    states = np.zeros((N + 1, 4))
    states[:, :2] = references - errors
    stats = {"step_time": np.full(N, 1e-3)}
    if gain_hat is not None:
        stats["gain_hat"] = gain_hat
    return Result(
        time=time,
        states=states,
        inputs=np.zeros((N, 2)),
        references=references,
        actuator_gains=np.ones((N, 2)) if gains is None else gains,
        stats=stats,
        events=[
            {"type": "fault_alarm", "actuator": a, "time": t}
            for t, a in ((t, 0) if np.isscalar(t) else t for t in alarms)
        ],
        facts=RunFacts(
            name="made",
            dt=DT,
            labels={"outputs": ["th1", "th2"], "states": [], "inputs": ["tau1", "tau2"]},
            output_index=(0, 1),
            step_samples=(0, 50),
            chi_shift=0,
            faults=ExperimentConfig.from_dict({"faults": faults}).faults,
        ),
    )


def typed(faults):
    """The fault objects of config mappings."""
    return ExperimentConfig.from_dict({"faults": faults}).faults


def ftc_metrics(result, **options):
    """The metrics of a hand-made run, from the faults it carries."""
    return ftc_of_faults(result, **options)


def deviation():
    """0 before 2 s, 3 deg from 2.0 to 2.9 s, 0.5 deg after (recovered at 3.0 s); then a
    second fault at 6 s leaves 2 deg to the end (never recovers)."""
    d = np.zeros(N + 1)
    d[20:30] = 3.0
    d[30:60] = 0.5
    d[60:] = 2.0
    d[25] = 4.0  # the peak of the first window
    return d


FAULTS = [{"type": "loss", "start_time": 2.0}, {"type": "bias", "start_time": 6.0}]


def test_detection_delay_and_false_alarms():
    m = ftc_metrics(make_result(deviation(), FAULTS, alarms=(1.0, 2.4, 6.5)))
    assert m["fault_time_s"] == 2.0
    assert m["detection_delay_s"] == pytest.approx(0.4)
    assert m["false_alarms"] == 1
    none = ftc_metrics(make_result(deviation(), FAULTS, alarms=(0.5,)))
    assert none["detection_delay_s"] is None and none["false_alarms"] == 1
    # without a fault every alarm is false and nothing is detected
    healthy = ftc_metrics(make_result(deviation(), [], alarms=(1.0, 7.0)))
    assert healthy["false_alarms"] == 2 and healthy["detection_delay_s"] is None
    assert healthy["recovery_time_s"] == [] and healthy["chi_before_fault"] is None


def test_faults_listed_out_of_time_order_take_the_earliest_onset():
    """The first onset is the earliest ``start_time``, not the first fault of the config;
    per-fault lists stay in config order.

    Bug this catches: ``first = min(onsets)`` changed to ``first = onsets[0]`` in
    ``ftc_metrics`` (fault time 6.0, detection delay 0.5 and 2 false alarms here).
    """
    m = ftc_metrics(make_result(deviation(), FAULTS[::-1], alarms=(1.0, 2.4, 6.5)))
    assert m["fault_time_s"] == 2.0
    assert m["detection_delay_s"] == pytest.approx(0.4)
    assert m["false_alarms"] == 1
    assert m["recovery_time_s"] == [None, pytest.approx(1.0)]
    assert m["max_deviation_deg"] == pytest.approx([2.0, 4.0])
    assert m["chi_before_fault"]["th1"] == 0.0  # nothing before 2 s


def test_recovery_time_and_max_deviation_per_fault():
    m = ftc_metrics(make_result(deviation(), FAULTS), recovery_band_deg=1.0)
    assert m["recovery_time_s"][0] == pytest.approx(1.0)  # inside the band from 3.0 s on
    assert m["recovery_time_s"][1] is None  # 2 deg at the end of its window
    assert m["max_deviation_deg"] == pytest.approx([4.0, 2.0])
    # a wider band: the first fault never left it, the second recovers at once
    wide = ftc_metrics(make_result(deviation(), FAULTS), recovery_band_deg=5.0)
    assert wide["recovery_time_s"] == [0.0, 0.0] and wide["recovery_band_deg"] == 5.0
    # the window ends with the scoring interval: a late spike in the next one does not count
    d = deviation()
    d[55] = 30.0
    assert ftc_metrics(make_result(d, FAULTS[:1]))["max_deviation_deg"] == [4.0]


def test_a_fault_after_the_run_has_an_empty_window():
    m = ftc_metrics(make_result(deviation(), [{"start_time": 20.0}]))
    assert m["recovery_time_s"] == [None] and m["max_deviation_deg"] == [None]


def test_chi_before_fault():
    m = ftc_metrics(make_result(deviation(), FAULTS, pre_error=0.01))
    assert m["chi_before_fault"]["th1"] == 0.0
    assert m["chi_before_fault"]["th2"] == pytest.approx(20 * 1e-4)  # samples 0..19


def test_identification_error_is_the_median_over_the_last_interval():
    gains = np.ones((N, 2))
    gains[20:, 0] = 0.5
    gain_hat = np.full((N, 2), np.nan)  # actuator 1 is not identified
    gain_hat[:, 0] = 1.0
    gain_hat[50:80, 0] = 0.52
    gain_hat[80:, 0] = 0.6
    m = ftc_metrics(make_result(deviation(), FAULTS, gain_hat=gain_hat, gains=gains))
    assert m["identification_error"] == {"0": pytest.approx(0.02)}
    assert m["identified_gain"] == {"0": pytest.approx(0.52)} and m["true_gain"] == {"0": 0.5}
    assert ftc_metrics(make_result(deviation(), FAULTS))["identification_error"] == {}
    # a run shorter than its reference: the last interval that has samples
    short = make_result(deviation(), FAULTS, gain_hat=gain_hat, gains=gains)
    short.facts.step_samples = (0, 50, 200)
    assert ftc_metrics(short)["identification_error"] == {"0": pytest.approx(0.02)}


def test_result_metrics_carry_ftc_and_p99_and_serialize():
    metrics = make_result(deviation(), FAULTS, alarms=(2.4,)).metrics(recovery_band_deg=1.0)
    assert metrics["ftc"]["detection_delay_s"] == pytest.approx(0.4)
    assert metrics["step_time_ms"]["p99"] == pytest.approx(1.0)
    json.dumps(metrics)


def test_isolation_false_alarms_on_healthy_actuators_and_missed_detections():
    faults = [{"type": "loss", "actuator": 0, "start_time": 2.0}]
    right = ftc_metrics(make_result(deviation(), faults, alarms=((2.3, 0),)))
    assert right["isolated"] and right["false_alarms"] == 0 and right["missed_detections"] == 0
    # the healthy actuator alarms too (even later): not isolated, one false alarm
    both = ftc_metrics(make_result(deviation(), faults, alarms=((2.3, 0), (7.0, 1))))
    assert not both["isolated"] and both["false_alarms_healthy"] == 1
    assert both["detection_delay_s"] == pytest.approx(0.3)
    # the healthy one first: the faulty one's alarm is still its detection
    wrong = ftc_metrics(make_result(deviation(), faults, alarms=((2.1, 1), (2.5, 0))))
    assert not wrong["isolated"] and wrong["per_fault"][0]["detection_delay_s"] == pytest.approx(
        0.5
    )
    missed = ftc_metrics(make_result(deviation(), faults, alarms=((1.0, 0),)))
    assert missed["isolated"] is False and missed["missed_detections"] == 1
    assert missed["false_alarms_before_onset"] == 1 and missed["detection_delay_s"] is None


def test_two_faults_are_scored_per_fault():
    faults = [
        {"type": "loss", "actuator": 0, "start_time": 2.0},
        {"type": "loss", "actuator": 1, "start_time": 6.0},
    ]
    m = ftc_metrics(make_result(deviation(), faults, alarms=((2.2, 0), (6.4, 1))))
    assert m["isolated"] and [p["detection_delay_s"] for p in m["per_fault"]] == pytest.approx(
        [0.2, 0.4]
    )
    only_first = ftc_metrics(make_result(deviation(), faults, alarms=((2.2, 0),)))
    assert not only_first["isolated"] and only_first["missed_detections"] == 1


def test_gain_settling_time():
    faults = [{"type": "loss", "actuator": 0, "gain": 0.5, "start_time": 2.0}]
    gains = np.ones((N, 2))
    gains[20:, 0] = 0.5
    gain_hat = np.full((N, 2), np.nan)
    gain_hat[:, 0] = 1.0
    gain_hat[25:, 0] = 0.56  # outside the 0.05 band
    gain_hat[27:, 0] = 0.53
    m = ftc_metrics(make_result(deviation(), faults, gain_hat=gain_hat, gains=gains))
    assert m["per_fault"][0]["gain_settling_s"] == pytest.approx(0.7)
    gain_hat[-1, 0] = 0.7  # leaves the band at the end: never settled
    m = ftc_metrics(make_result(deviation(), faults, gain_hat=gain_hat, gains=gains))
    assert m["per_fault"][0]["gain_settling_s"] is None


def settling(gain_hat_0, truth_0=0.5, start_time=2.0):
    """gain_settling_s of a loss on actuator 0 at ``start_time`` to ``truth_0``, with
    the estimate ``gain_hat_0`` (N,) of actuator 0."""
    faults = [{"type": "loss", "actuator": 0, "gain": truth_0, "start_time": start_time}]
    gains = np.ones((N, 2))
    gains[20:, 0] = truth_0
    gain_hat = np.full((N, 2), np.nan)
    gain_hat[:, 0] = gain_hat_0
    m = ftc_metrics(make_result(deviation(), faults, gain_hat=gain_hat, gains=gains))
    return m["per_fault"][0]["gain_settling_s"]


def test_gain_settling_counts_the_onset_sample_and_settles_at_once_or_at_the_last_sample():
    estimate = np.full(N, 0.5)
    assert settling(estimate) == 0.0  # right from the onset on
    estimate[20] = 1.0  # the onset sample (2.0 s) still at the healthy gain
    assert settling(estimate) == pytest.approx(DT)
    estimate[N - 2] = 0.7  # leaves the band at the second to last sample
    assert settling(estimate) == pytest.approx((N - 1) * DT - 2.0)


def test_an_estimate_exactly_on_the_gain_band_is_within_it():
    estimate = np.full(N, 0.1)
    estimate[20:30] = 0.05  # |0.05 - 0.1| == GAIN_BAND in floating point
    assert abs(0.05 - 0.1) == GAIN_BAND
    assert settling(estimate, truth_0=0.1) == 0.0


def test_gain_settling_of_a_fault_after_the_identified_samples_is_none():
    assert settling(np.full(N, 0.5), start_time=20.0) is None


def test_a_locks_onset_speed_is_none_past_the_run_or_without_speeds_in_the_state():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Lock:
        joint: int
        start_time: float

    result = make_result(deviation(), [])
    result.states[:, 3] = 0.25  # th2's speed, rad/s
    assert ftc_of_faults(result, faults=[Lock(1, 2.0)])["per_fault"][0][
        "onset_speed_rad_s"
    ] == pytest.approx(0.25)
    late = ftc_of_faults(result, faults=[Lock(1, 20.0)])  # after the last sample
    assert late["per_fault"][0]["onset_speed_rad_s"] is None
    result.states = result.states[:, :2]  # angles only
    assert ftc_of_faults(result, faults=[Lock(1, 2.0)])["per_fault"][0]["onset_speed_rad_s"] is None


def test_the_faults_passed_in_before_the_runs_own():
    result = make_result(deviation(), [], alarms=(2.4,))
    assert ftc_of_faults(result)["fault_time_s"] is None  # the run's own: none
    m = ftc_of_faults(result, typed(FAULTS))
    assert m["fault_time_s"] == 2.0 and m["detection_delay_s"] == pytest.approx(0.4)
    assert result.metrics(faults=typed(FAULTS))["ftc"]["false_alarms"] == 0


def test_an_alarm_at_the_onset_is_a_detection_with_no_delay():
    for at in (2.0, 2.0 - 1e-12):  # the onset, or the sample computed as 1.9999... s
        m = ftc_metrics(make_result(deviation(), FAULTS, alarms=(at,)))
        assert m["detection_delay_s"] == pytest.approx(0.0, abs=1e-11)
        assert m["false_alarms"] == 0


def test_the_window_starts_at_the_onset_sample():
    """Only the onset sample leaves the band: recovery one sample later."""
    d = np.zeros(N + 1)
    d[20] = 3.0
    m = ftc_metrics(make_result(d, FAULTS[:1]))
    assert m["max_deviation_deg"] == pytest.approx([3.0])
    assert m["recovery_time_s"] == [pytest.approx(DT)]


def test_a_fault_on_an_interval_boundary_is_scored_in_the_interval_it_starts():
    """Onset at 5.1 s, the first sample of the second interval [51, 101)."""
    d = np.zeros(N + 1)
    d[51:61] = 2.0
    m = ftc_metrics(make_result(d, [{"start_time": 5.1}]))
    assert m["max_deviation_deg"] == pytest.approx([2.0])
    assert m["recovery_time_s"] == [pytest.approx(1.0)]


def test_a_run_without_faults_has_no_fault_and_every_alarm_is_false():
    result = make_result(deviation(), [], alarms=(1.0,))
    m = ftc_metrics(result)
    assert m["fault_time_s"] is None and m["false_alarms"] == 1


def test_an_actuator_without_estimates_in_the_last_interval_does_not_hide_the_next():
    gain_hat = np.full((N, 2), 0.8)
    gain_hat[50:, 0] = np.nan  # actuator 0 identified before the last interval only
    m = ftc_metrics(make_result(deviation(), FAULTS, gain_hat=gain_hat))
    assert m["identified_gain"] == {"1": pytest.approx(0.8)}


def test_a_deviation_on_the_band_is_inside_it():
    time = np.arange(4) * DT
    assert recovery_after(time, [2.0, 1.0, 1.0, 1.0], (0, 4), 0.0, band=1.0) == (
        pytest.approx(DT),
        2.0,
    )
    assert recovery_after(time, [1.0, 1.0, 1.0, 1.0], (0, 4), 0.0, band=1.0) == (0.0, 1.0)


def test_a_lock_is_detected_by_a_joint_lock_event_on_its_joint():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Lock:  # what the metrics read of a lock fault
        joint: int
        start_time: float

    lock = Lock(joint=1, start_time=2.0)
    result = make_result(deviation(), [])
    result.events = [
        {"type": "fault_alarm", "actuator": 1, "time": 2.1},  # a gain alarm is not a lock's
        {"type": "joint_lock", "joint": 1, "time": 2.3},
    ]
    result.states[:, 3] = np.linspace(0.0, 1.0, N + 1)  # th2's speed, rad/s
    m = ftc_of_faults(result, faults=[lock])
    assert m["per_fault"][0]["joint"] == 1 and m["per_fault"][0]["actuator"] is None
    assert m["per_fault"][0]["onset_speed_rad_s"] == pytest.approx(0.2)  # at sample 20
    assert m["detection_delay_s"] == pytest.approx(0.3) and m["missed_detections"] == 0
    assert not m["isolated"] and m["false_alarms_healthy"] == 1  # the alarm on actuator 1
    result.events = result.events[1:]
    assert ftc_of_faults(result, faults=[lock])["isolated"]
    result.events = [{"type": "joint_lock", "joint": 0, "time": 2.3}]
    wrong = ftc_of_faults(result, faults=[lock])
    assert wrong["missed_detections"] == 1 and wrong["false_alarms_healthy"] == 1


def test_a_sensor_fault_is_detected_by_a_sensor_alarm_on_its_sensor():
    bias = [{"type": "sensor_bias", "sensor": 1, "offset": 0.01, "start_time": 2.0}]
    result = make_result(deviation(), bias)
    result.events = [{"type": "sensor_alarm", "sensor": 1, "time": 2.2}]
    m = ftc_metrics(result)
    assert m["per_fault"][0]["sensor"] == 1 and m["per_fault"][0]["actuator"] is None
    assert m["detection_delay_s"] == pytest.approx(0.2) and m["isolated"]
    assert m["false_alarms"] == 0 and m["false_sensor_alarms"] == 0
    # taken for an actuator's: a false alarm on a healthy channel, not isolated
    result.events = [{"type": "fault_alarm", "actuator": 1, "time": 2.1}] + result.events
    m = ftc_metrics(result)
    assert not m["isolated"] and m["false_alarms_healthy"] == 1 and m["false_sensor_alarms"] == 0
    result.events = [{"type": "sensor_alarm", "sensor": 0, "time": 2.2}]
    m = ftc_metrics(result)
    assert m["missed_detections"] == 1 and m["false_sensor_alarms"] == 1 and not m["isolated"]


def test_a_sensor_alarm_on_an_actuator_fault_run_is_a_false_sensor_alarm():
    result = make_result(deviation(), [{"actuator": 0, "gain": 0.5, "start_time": 2.0}], [2.1])
    result.events.append({"type": "sensor_alarm", "sensor": 0, "time": 3.0})
    m = ftc_metrics(result)
    assert m["per_fault"][0]["sensor"] is None and m["per_fault"][0]["detected"]
    assert m["false_sensor_alarms"] == 1 and m["false_alarms_healthy"] == 1
    assert not m["isolated"]
    quiet = make_result(deviation(), [])
    quiet.events = [{"type": "sensor_alarm", "sensor": 1, "time": 1.0}]
    assert ftc_metrics(quiet)["false_sensor_alarms"] == 1


def test_tool_metrics_report_the_orientation_error_beside_the_position_error():
    """Over the run, before the onset (from the first sample) and after it."""
    time = np.arange(6) * DT
    positions = np.zeros((6, 3))
    positions[:, 0] = 1e-3 * np.array([4.0, 1.0, 1.0, 8.0, 2.0, 1.0])  # mm off, onset at 0.3 s
    orientation = np.array([3.0, 1.0, 1.0, 6.0, 1.0, 1.0])  # deg
    tool = tool_metrics(time, np.zeros((6, 3)), positions, 0.3, 5.0, orientation=orientation)
    assert tool == {
        "rms_mm": pytest.approx(np.sqrt(87 / 6)),
        "max_mm": pytest.approx(8.0),
        "orientation_rms_deg": pytest.approx(np.sqrt(49 / 6)),
        "orientation_max_deg": 6.0,
        "onset_s": 0.3,
        "before": {
            "rms_mm": pytest.approx(np.sqrt(6.0)),
            "max_mm": pytest.approx(4.0),  # the first sample's
            "orientation_rms_deg": pytest.approx(np.sqrt(11 / 3)),
            "orientation_max_deg": 3.0,
        },
        "after": {
            "rms_mm": pytest.approx(np.sqrt(23.0)),
            "max_mm": pytest.approx(8.0),
            "orientation_rms_deg": pytest.approx(np.sqrt(38 / 3)),
            "orientation_max_deg": 6.0,
        },
        "recovery_s": pytest.approx(DT),  # the last sample outside 5 mm is at 0.3 s
        "band_mm": 5.0,
    }


def test_alarms_listed_out_of_time_order_detect_at_the_earliest():
    faults = [{"type": "loss", "actuator": 0, "start_time": 2.0}]
    m = ftc_metrics(make_result(deviation(), faults, alarms=((2.5, 0), (2.3, 0))))
    assert m["detection_delay_s"] == pytest.approx(0.3) and m["isolated"]


def test_an_alarm_naming_no_actuator_is_first_at_a_tie_only_when_it_was_raised_first():
    """Of alarms at the same time the one raised first is the run's first alarm; one that
    names no channel (``{"type": "fault_alarm", "time": s}``) does not isolate."""
    faults = [{"type": "loss", "actuator": 0, "start_time": 2.0}]
    result = make_result(deviation(), faults)
    named = {"type": "fault_alarm", "actuator": 0, "time": 2.3}
    result.events = [{"type": "fault_alarm", "time": 2.3}, named]
    m = ftc_metrics(result)
    assert m["isolated"] is False and m["detection_delay_s"] == pytest.approx(0.3)
    assert m["false_alarms"] == 0 and m["missed_detections"] == 0
    result.events = [named, {"type": "fault_alarm", "actuator": None, "time": 2.3}]
    assert ftc_metrics(result)["isolated"] is True


def test_an_actuator_fault_names_its_actuator_only_and_has_no_onset_speed():
    result = make_result(deviation(), [{"actuator": 1, "gain": 0.5, "start_time": 2.0}])
    result.states[:, 3] = 0.25  # th2 moves at the onset: a lock's speed, not a loss's
    result.events = [{"type": "fault_alarm", "actuator": 1, "time": 2.2}]
    assert ftc_metrics(result)["per_fault"] == [
        {
            "actuator": 1,
            "joint": None,
            "sensor": None,
            "onset_s": 2.0,
            "detected": True,
            "detection_delay_s": pytest.approx(0.2),
            "gain_settling_s": None,  # nothing identified
            "onset_speed_rad_s": None,
        }
    ]


def test_a_fault_on_no_channel_is_neither_isolated_nor_missed():
    """A fault without an actuator, joint or sensor: no diagnoser can name it."""
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Disturbance:
        start_time: float

    result = make_result(deviation(), [], alarms=((2.3, 0),))
    m = ftc_of_faults(result, faults=[Disturbance(2.0)])
    assert m["isolated"] is None and m["missed_detections"] == 0
    assert m["per_fault"][0]["detected"] is False and m["detection_delay_s"] is None
    assert m["false_alarms_healthy"] == 1  # no channel is faulty
