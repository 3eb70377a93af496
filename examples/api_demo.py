"""Nominal NMPC on the arm with the 50 % tau1 fault at 8 s, through the Python API."""

from pathlib import Path

from toolbox.controllers import NMPC, Bobyqa
from toolbox.experiment import Rig, run_closed_loop
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS
from toolbox.references import StepReference


def main(out: Path = Path("runs/api_demo"), duration: float = 40.0) -> None:
    plant = RobotArm2DOF(faults=[ActuatorFault(actuator=0, gain=0.5, start_time=8.0)])
    nmpc = NMPC(AnalyticPredictor(plant), Bobyqa(), PRESETS["table2"])  # the paper's Table 2
    result = run_closed_loop(Rig(plant, nmpc, StepReference()), duration, progress=True)
    print("chi (rad^2):", result.metrics()["chi"])
    result.save(out / "result.npz")
    result.plot(out / "trajectories.png", title="nominal NMPC, fault at 8 s")
    print(f"wrote {out}/")


if __name__ == "__main__":
    main()
