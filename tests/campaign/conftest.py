"""Tiny sweeps for the campaign tests: analytic predictor, SQP, 0.3 s runs, horizon 5."""

import pytest
import yaml

TINY_BASE = {
    "name": "tiny",
    "duration": 0.3,
    "reference": {"times": [0.0, 0.15], "angles_deg": [[10.0, -5.0], [0.0, 5.0]]},
    "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.1}],
    "controller": {
        "predictor": "analytic",
        "optimizer": "sqp",
        "sqp": {"compile": False},
        "nmpc": {"horizon": 5, "control_horizon": 2},
    },
}


def write_sweep(folder, sweep: dict, base: dict | None = None):
    """Write ``configs/base.yaml`` and ``sweeps/sweep.yaml`` (naming the base relatively)."""
    (folder / "configs").mkdir(parents=True, exist_ok=True)
    (folder / "sweeps").mkdir(parents=True, exist_ok=True)
    (folder / "configs" / "base.yaml").write_text(yaml.safe_dump(base or TINY_BASE))
    path = folder / "sweeps" / "sweep.yaml"
    path.write_text(yaml.safe_dump({"base": "../configs/base.yaml", **sweep}, sort_keys=False))
    return path


@pytest.fixture
def tiny_sweep(tmp_path):
    def make(sweep: dict, base: dict | None = None):
        return write_sweep(tmp_path, sweep, base)

    return make
