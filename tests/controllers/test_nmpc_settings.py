"""NMPCSettings: every rule at its boundary, with the key and the whole message of its error."""

import pytest

from toolbox.config import ConfigError
from toolbox.controllers.nmpc import MAX_HORIZON, NMPCSettings

OK = {"horizon": 10, "control_horizon": 3}

BAD = [  # the bad values, the key, the whole message
    ({"control_horizon": 0}, "control_horizon", "must be >= 1, got 0"),
    ({"horizon": 2}, "horizon", "must be >= control_horizon (3), got 2"),
    ({"horizon": MAX_HORIZON + 1}, "horizon",
     f"must be <= {MAX_HORIZON} samples (the NLP grows with it), got {MAX_HORIZON + 1}"),
    ({"limit_weight": 0.0}, "limit_weight", "must be > 0, got 0.0"),
    ({"move_weights": (0.1, -1e-12)}, "move_weights", "weights must be >= 0, got [0.1, -1e-12]"),
    ({"tracking_weights": (-1.0, 1.0)}, "tracking_weights",
     "weights must be >= 0, got [-1.0, 1.0]"),
    ({"change_weights": (-1.0,)}, "change_weights", "weights must be >= 0, got [-1.0]"),
    ({"velocity_weights": (-1.0,)}, "velocity_weights", "weights must be >= 0, got [-1.0]"),
    ({"tool_weights": (-1.0,)}, "tool_weights", "weights must be >= 0, got [-1.0]"),
    ({"posture_weights": (-1.0,)}, "posture_weights", "weights must be >= 0, got [-1.0]"),
    ({"orientation_weights": (-1.0,)}, "orientation_weights", "weights must be >= 0, got [-1.0]"),
    ({"torque_min": (-1.0, 2.0), "torque_max": (1.0, 2.0)}, "torque_min",
     "must be below torque_max entry by entry, got [-1.0, 2.0] and [1.0, 2.0]"),
    ({"torque_min": (-1.0,), "torque_max": (1.0, 2.0)}, "torque_min",
     "must be below torque_max entry by entry, got [-1.0] and [1.0, 2.0]"),
    ({"offset": "integral"}, "offset",
     "expected parallel_model or disturbance_observer, got 'integral'"),
    ({"offset": "disturbance_observer", "prediction_start": "measurement"}, "prediction_start",
     "applies to offset: parallel_model only (offset: disturbance_observer predicts from the "
     "estimate of the state and the disturbances), got 'measurement'"),
    ({"offset": "disturbance_observer", "offset_correction": False}, "offset_correction",
     "applies to offset: parallel_model only (offset: disturbance_observer predicts from the "
     "estimate of the state and the disturbances), got False"),
    ({"move_max": (1.0, 0.0)}, "move_max", "must be > 0, got [1.0, 0.0]"),
]  # fmt: skip

GOOD = [  # each rule's boundary value that passes
    {"horizon": 1, "control_horizon": 1},
    {"horizon": MAX_HORIZON, "control_horizon": MAX_HORIZON},
    {"limit_weight": 1e-300, "move_weights": (0.0, 0.0), "tracking_weights": (0.0, 0.0)},
    {"torque_min": (-1.0, 1.9), "torque_max": (1.0, 2.0), "move_max": (1e-9, 1e-9)},
    {"offset": "disturbance_observer"},
]


@pytest.mark.parametrize("values, key, message", BAD)
def test_a_bad_setting_names_its_key_and_says_what_was_wrong(values, key, message):
    with pytest.raises(ConfigError) as error:
        NMPCSettings(**{**OK, **values})
    assert (error.value.path, error.value.message) == (key, message)


@pytest.mark.parametrize("values", GOOD)
def test_each_rule_accepts_its_boundary(values):
    made = NMPCSettings(**{**OK, **values})
    assert all(getattr(made, k) == v for k, v in values.items())
