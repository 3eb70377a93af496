"""From a URDF file to a fault campaign, in seven steps (docs/tutorial.md walks through it).

    python examples/tutorial.py [--out runs/tutorial] [--quick]

``--quick`` shortens every run (1.5 s instead of 12 s) and the sweep (8 runs instead
of 12); the tests run it so. The cells (``# %%``) open as a notebook with jupytext.
"""

# %% 0. Settings: where to write, how long to run
# --8<-- [start:settings]
import argparse
import json
from pathlib import Path

import numpy as np
import yaml
from dask.distributed import Client

from toolbox.campaign import load_sweep, run_sweep
from toolbox.config import ExperimentConfig
from toolbox.experiment import assemble, run_closed_loop
from toolbox.models import RobotArm2DOF, UrdfArm

ROOT = Path(__file__).resolve().parent
URDF = ROOT / "robots/arm2dof.urdf"

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", type=Path, default=Path("runs/tutorial"))
parser.add_argument("--quick", action="store_true", help="short runs (1.5 s) and an 8-run sweep")
args = parser.parse_args()
duration = 1.5 if args.quick else 12.0  # s
onset = duration / 3  # s, when the fault starts
args.out.mkdir(parents=True, exist_ok=True)
# --8<-- [end:settings]


# %% 1. Load the arm from its URDF file
# --8<-- [start:load]
arm = UrdfArm(URDF)
print(arm.joint_names, "torque limits (N m):", arm.input_limits)
# --8<-- [end:load]


# %% 2. Check its dynamics: the torque that holds it still, and the closed form
# --8<-- [start:check]
# The angles are measured from hanging down: at q = (90, 0) deg both links are level.
# Point masses m1 = m2 = 5 kg at the links' ends, l1 = l2 = 0.3 m, g = 9.81 m/s^2.
q = np.array([np.pi / 2, 0.0])
tau = arm.holding_torque(q)
by_hand = np.array([(5.0 + 5.0) * 9.81 * 0.3 + 5.0 * 9.81 * 0.3, 5.0 * 9.81 * 0.3])
print("holding torque at q = (90, 0) deg (N m):", tau.round(3), "by hand:", by_hand)
assert np.allclose(tau, by_hand), "the URDF's masses or lengths are not the ones expected"
arm.reset(np.r_[q, 0.0, 0.0])
print("drift over one sample under it (rad):", np.abs(arm.step(tau)[:2] - q).max())
# The paper's arm in closed form, the same parameters: the two models agree.
x, u = np.array([0.3, -0.5, 0.2, 0.1]), np.array([10.0, -4.0])
difference = np.abs(arm.rhs(x, u) - RobotArm2DOF().rhs(x, u)).max()
print(f"largest difference of dx/dt to the closed form: {difference:.1e}")
# --8<-- [end:check]


# %% 3. Nominal NMPC: a config as a dict, assembled into a rig and run
# --8<-- [start:nominal]
config = {
    "name": "tutorial_nominal",
    "duration": duration,
    "plant": {"type": "urdf", "params": {"urdf": str(URDF)}},
    "reference": {"times": [0.0, duration / 2], "angles_deg": [[40.0, -30.0], [-20.0, 30.0]]},
    "controller": {"optimizer": "sqp", "sqp": {"compile": False}},
}
nominal = run_closed_loop(assemble(ExperimentConfig.from_dict(config)), duration)
print("nominal, no fault: chi (rad^2)", nominal.metrics()["chi"])
nominal.plot(args.out / "nominal.png", title="nominal NMPC, no fault")
# --8<-- [end:nominal]


# %% 4. Add a fault: tau1 loses half its torque
# --8<-- [start:fault]
config["faults"] = [{"type": "loss", "actuator": 0, "gain": 0.5, "start_time": onset}]
faulty = run_closed_loop(assemble(ExperimentConfig.from_dict(config)), duration)
print("nominal, fault: chi (rad^2)", faulty.metrics()["chi"])
faulty.plot(args.out / "nominal_fault.png", title=f"nominal NMPC, tau1 at 50 % from {onset} s")
# --8<-- [end:fault]


# %% 5. The fault-tolerant decorators: robust (min-max over gains), adaptive (gain search)
# --8<-- [start:wrappers]
for wrapper in ("robust", "adaptive"):
    tolerant = dict(config, controller={**config["controller"], "wrappers": [{"type": wrapper}]})
    result = run_closed_loop(assemble(ExperimentConfig.from_dict(tolerant)), duration)
    print(f"{result.facts.controller}: chi (rad^2)", result.metrics()["chi"])
    result.plot(args.out / f"{wrapper}_fault.png", title=f"{wrapper} NMPC, tau1 at 50 %")
print("gain identified by the adaptive NMPC at the end:", result.identified_gains()[0][-1])
# --8<-- [end:wrappers]


# %% 6. A small campaign: fault magnitudes x onsets, nominal and adaptive
# --8<-- [start:campaign]
(args.out / "base.yaml").write_text(ExperimentConfig.from_dict(config).to_yaml())
sweep_file = args.out / "sweep.yaml"
sweep_file.write_text(
    yaml.safe_dump(
        {
            "base": "base.yaml",
            "grid": {
                "faults.0.gain": [0.3, 0.7] if args.quick else [0.3, 0.5, 0.7],
                "faults.0.start_time": [onset, duration / 2],
            },
            "variants": {
                "nominal": {},
                "adaptive": {"controller.wrappers": [{"type": "adaptive"}]},
            },
        }
    )
)
sweep = load_sweep(sweep_file)  # every run is validated before anything runs
print(f"{len(sweep.runs)} runs")
# One worker thread in this process: a script without a ``__main__`` guard (or a
# notebook) cannot start worker processes. ``toolbox sweep`` starts one per core.
with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
    run_sweep(sweep, args.out / "campaign", client=client, progress=False)
# --8<-- [end:campaign]


# %% 7. Read the summary and the figures
# --8<-- [start:summary]
summary = json.loads((args.out / "campaign/summary.json").read_text())
for variant, row in summary["variants"].items():
    print(f"{variant}: chi sum median {row['chi_sum']['median']:.4g} rad^2 over {row['runs']} runs")
print((args.out / "campaign/summary.md").read_text().split("\n## ")[0])
print("figures:", sorted(p.name for p in (args.out / "campaign").glob("*.png")))
# --8<-- [end:summary]
