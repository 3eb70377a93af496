"""The paper's fixed data: its fault, its Table 3, NMPC presets and the experiment configs.

Every per-signal value is written out, so the paper's numbers do not depend
on the defaults of the settings classes.
"""

from __future__ import annotations

from dataclasses import replace

from toolbox.config import ControllerConfig, ExperimentConfig
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.controllers.lqr import LQRSettings
from toolbox.controllers.nmpc import NMPCSettings
from toolbox.controllers.robust import RobustSettings
from toolbox.models.faults import ActuatorFault

#: The paper's fault: tau1 loses half its effectiveness at 8 s.
PAPER_FAULT = ActuatorFault(actuator=0, gain=0.5, start_time=8.0)

#: The paper's Table 3, chi (rad^2) per interval (a, b, c, d), fault at 8 s.
PAPER_TABLE3 = {
    "nominal": {"th1": [24.8, 99.3, 65.1, 64.7], "th2": [7.3, 11.3, 36.8, 21.0]},
    "robust": {"th1": [20.2, 74.0, 45.8, 47.5], "th2": [9.1, 1.1, 29.0, 2.3]},
    "adaptive": {"th1": [18.8, 52.8, 36.5, 30.3], "th2": [4.9, 2.3, 27.8, 0.4]},
}

_TABLE2 = NMPCSettings(
    horizon=15,
    control_horizon=6,
    move_weights=(0.01, 0.01),
    tracking_weights=(0.07, 1.4),
    change_weights=(900.0, 900.0),
    tracking_unit="deg",
    change_unit="rad",
    torque_min=(-120.0, -60.0),
    torque_max=(120.0, 60.0),
    move_max=(20.0, 20.0),
)

#: NMPC settings presets. ``table2``: the paper's Table 2 as printed, with the
#: tracking error in degrees and the per-step change in radians (docs/decisions.md, A3).
#: ``tuned``: the same with lambda_d ten times larger, which removes the
#: 11-12 % overshoot of the large th1 steps (docs/decisions.md).
PRESETS = {
    "table2": _TABLE2,
    "tuned": replace(_TABLE2, change_weights=(9000.0, 9000.0)),
}

#: The LQR baseline's weights and bounds (the arm's torque limits).
BASELINE_LQR = LQRSettings(
    state_weights=(2000.0, 2000.0, 10.0, 10.0),
    input_weights=(0.01, 0.01),
    integral_weights=(1000.0, 1000.0),
    torque_min=(-120.0, -60.0),
    torque_max=(120.0, 60.0),
)


def paper_configs(
    predictor: str = "fcc",
    optimizer: str = "bobyqa",
    duration: float = 40.0,
    preset: str = "table2",
) -> dict[str, ExperimentConfig]:
    """The paper's four experiments: nominal without and with the fault, robust, adaptive.

    Keys ``nominal_nofault``, ``nominal``, ``robust``, ``adaptive``; each
    config is named ``{key}_{predictor}_{optimizer}``.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    base = ExperimentConfig(
        duration=duration,
        controller=ControllerConfig(predictor=predictor, optimizer=optimizer, nmpc=PRESETS[preset]),
    )
    fault = (PAPER_FAULT,)
    with_wrappers = {
        "nominal_nofault": ((), ()),
        "nominal": (fault, ()),
        "robust": (fault, (RobustSettings(),)),
        "adaptive": (fault, (AdaptiveSettings(),)),
    }
    return {
        name: replace(
            base,
            name=f"{name}_{predictor}_{optimizer}",
            faults=faults,
            controller=replace(base.controller, wrappers=wrappers),
        )
        for name, (faults, wrappers) in with_wrappers.items()
    }


def baseline_config(duration: float = 40.0) -> ExperimentConfig:
    """The python-control LQR baseline on the same profile and fault (a non-predictive row)."""
    base = ExperimentConfig(duration=duration)
    return replace(
        base,
        name="lqr_baseline",
        faults=(PAPER_FAULT,),
        controller=replace(base.controller, type="lqr", lqr=BASELINE_LQR),
        chi_shift=PRESETS["table2"].horizon,
    )
