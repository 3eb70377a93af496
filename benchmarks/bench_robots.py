"""Benchmark: fault-tolerant NMPC on real robot arms in real time, in one process.

Three arms: the paper's 2-DOF arm, the UR5 (``robot: ur5``, 6 joints) and the
Franka Panda (``robot: panda``, 7 joints, from its ``home`` posture). Each runs
the same experiment: a sine reference on every joint, a 50 % actuator loss on
one joint, the adaptive NMPC over every actuator with the ``rti`` optimizer,
compiled. The adaptive wrapper's diagnoser is the paper's gain search on the 2-DOF
arm and the momentum observer on the URDF arms (the other one is a variant row).
The URDF arms' predictor takes one RK4 step per sample (``--substeps``), their
plant four, their momentum observer's model one (``--momentum-substeps``; a variant
row has it on the plant's four). Per arm:

- the compile time of the first build (a fresh compile cache, unless
  ``--reuse-cache``; wall per function, and the compiler's CPU) and of a second build
  from that cache;
- the wall and the CPU time (``time.thread_time``) of a control step (median, p99,
  max, ms) against the sample time;
- chi (sum over the sine's periods and the joints, rad^2) and solver failures;
- which identified gains moved (|g - 1| > ``MOVED``): only the faulted joint's?
- the SX instruction counts of the dynamics, of one prediction step and of one RTI
  iteration, and the CPU time of each compiled part per call: where the time goes;
- variant rows in the same run, with their ratios to the compiled ``rti`` (wall and
  CPU): two earlier builds of ``rti``, also with ``--skip-variants``, with how far their
  torques, chi and gains are from the shipped build's: :func:`previous_rti` (every
  state's sensitivity, the Gauss-Newton function at -O0) and :func:`per_sample_o0`
  (the EKF step and the momentum sample at -O0, the objective inlined over the
  horizon); ``rti`` with ``formulation:
  multiple_shooting`` (HPIPM), the dense ``sqp`` (compiled, same cache) and the other
  diagnoser for the whole run, the momentum observer with its gain fitted to the
  readings (``identification: readings``, :data:`FIT_STEPS` of its model steps per
  sample: the samples after the alarm, in the p99 and max), and ``rti`` on CasADi's
  virtual machine (compile off) for the first ``--vm-steps`` steps (the ratio over the
  same steps).

Run it at the default priority on a machine shared with other jobs: the CPU times and
the ratios within one run are the numbers to compare.

Usage::

    PYTHONPATH=. python benchmarks/bench_robots.py [--duration 6] [--large-flags=-Og]
        [--arms arm2dof ur5 panda] [--reuse-cache] [--out benchmarks/bench_robots.json]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_nmpc import stats_ms  # noqa: E402

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.controllers import codegen, nmpc_problem  # noqa: E402
from toolbox.controllers.base import layers  # noqa: E402
from toolbox.controllers.optimizers.problem import Problem  # noqa: E402
from toolbox.diagnosers import momentum  # noqa: E402
from toolbox.estimators import ekf  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop, versions  # noqa: E402
from toolbox.io import write_json  # noqa: E402
from toolbox.plant_config import build_plant  # noqa: E402

MOVED = 0.1
"""An identified gain "moved" when |g - 1| exceeds this at the end of the run."""

UR5_HOME = [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]  # deg, the UR "home" posture
PANDA_HOME = [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]  # deg, UrdfArm.from_robot("panda").home

URDF_NMPC = {
    "horizon": 15,
    "control_horizon": 6,
    "tracking_unit": "deg",
    "change_unit": "rad",
    "offset": "disturbance_observer",
}


def _sine(home_deg, amplitude_deg):
    n = len(home_deg)
    return {
        "type": "sine",
        "amplitude_deg": [amplitude_deg] * n,
        "frequency_hz": [0.2] * n,
        "offset_deg": list(home_deg),
        "phase_deg": [180.0 * (i % 2) for i in range(n)],  # from home, joints in turn opposite
    }


#: Model steps of the momentum observer's fit to the readings per sample in its row (a
#: fit is about 100: three replays of a 0.5 s window at 15 ms), as in the robots' configs.
FIT_STEPS = 4

ARMS = {
    "arm2dof": {
        "plant": None,  # the paper's arm
        "reference": _sine([0.0, 0.0], 20.0),
        "fault": 0,  # tau1
        "nmpc": None,  # the paper's Table 2 NMPC
        "diagnoser": "search",  # the paper's gain search
    },
    "ur5": {
        "plant": {"type": "urdf", "params": {"robot": "ur5"}, "n_substeps": 4},
        "home": UR5_HOME,
        "reference": _sine(UR5_HOME, 10.0),
        "fault": 2,  # the elbow
        "nmpc": URDF_NMPC,
        "diagnoser": "momentum",
    },
    "panda": {
        "plant": {"type": "urdf", "params": {"robot": "panda"}, "n_substeps": 4},
        "home": PANDA_HOME,
        "reference": _sine(PANDA_HOME, 10.0),
        "fault": 3,  # joint 4
        "nmpc": URDF_NMPC,
        "diagnoser": "momentum",
    },
}


def make_config(
    arm: str, duration: float, optimizer: str = "rti", compile_: bool = True, options=None
):
    """The arm's experiment: sine on every joint, 50 % loss on one joint at duration / 4,
    adaptive NMPC over every actuator. ``options``: ``substeps`` (the URDF arms'
    predictor's RK4 sub-steps per sample), ``diagnoser`` (the adaptive wrapper's),
    ``identification`` (the momentum observer's, default ``momentum``) and
    ``fit_steps_per_sample`` (of its fit to the readings, docs/robots.md),
    ``momentum_substeps`` (the URDF arms' momentum observer's model; 0 or None: the
    plant's)."""
    options = options or {}
    spec = ARMS[arm]
    n = len(spec["reference"]["offset_deg"])
    data = {
        "name": f"bench_robots_{arm}_{optimizer}",
        "duration": duration,
        "reference": spec["reference"],
        "faults": [{"actuator": spec["fault"], "gain": 0.5, "start_time": duration / 4}],
        "controller": {
            "predictor": "analytic",
            "optimizer": optimizer,
            optimizer: {"compile": compile_, **options.get("optimizer", {})},
            "wrappers": [{"type": "adaptive", "actuators": list(range(n))}],
        },
    }
    diagnoser = options.get("diagnoser") or spec["diagnoser"]
    wrapper = data["controller"]["wrappers"][0]
    if diagnoser == "search":  # the search's compile is the wrapper's own key
        wrapper["compile"] = compile_
    else:
        wrapper["diagnoser"] = {"type": diagnoser, "compile": compile_}
        if diagnoser == "momentum":  # the fit to the readings is a lump on 6 and 7 joints
            wrapper["diagnoser"]["identification"] = options.get("identification", "momentum")
            if options.get("fit_steps_per_sample"):
                wrapper["diagnoser"]["fit_steps_per_sample"] = options["fit_steps_per_sample"]
        if spec["plant"] is not None and options.get("momentum_substeps"):
            wrapper["diagnoser"]["n_substeps"] = options["momentum_substeps"]
    if spec["plant"] is not None:
        home = np.deg2rad(spec["home"]).tolist()
        data["plant"] = {**spec["plant"], "initial_state": home + [0.0] * n}
        data["controller"]["nmpc"] = spec["nmpc"]
        data["controller"]["estimator"] = {"type": "ekf", "compile": compile_}
        data["controller"]["analytic"] = {"n_substeps": options.get("substeps", 1)}
    return ExperimentConfig.from_dict(data)


@contextmanager
def previous_rti():
    """Build the ``rti`` iteration as before: the sensitivities of every state (the
    disturbance observer's held torques too) and its Gauss-Newton function at
    ``codegen.LARGE_FLAGS`` (-O0) above ``codegen.LARGE_INSTRUCTIONS``. The same math:
    the held states' sensitivities are zero."""
    moving, bound = nmpc_problem.moving_states, codegen.HOT_INSTRUCTIONS
    nmpc_problem.moving_states = lambda x_next, x: list(range(x.numel()))
    codegen.HOT_INSTRUCTIONS = 0  # no function is compiled with codegen.HOT_FLAGS
    try:
        yield
    finally:
        nmpc_problem.moving_states, codegen.HOT_INSTRUCTIONS = moving, bound


@contextmanager
def per_sample_o0():
    """Build with the per-sample functions at -O0: the EKF's step and the momentum sample not
    ``hot`` (``codegen.LARGE_FLAGS``, -O0, above ``codegen.LARGE_INSTRUCTIONS``) and the
    RTI's objective inlined over the horizon (``Problem.objective``, not
    ``Problem.staged_objective``). The same math, summed in another order."""
    staged = Problem.__dict__["staged_objective"]
    Problem.staged_objective = property(lambda problem: problem.objective)
    originals = {module: module.compile_function for module in (ekf, momentum)}
    for module, compile_function in originals.items():
        module.compile_function = lambda f, *args, c=compile_function, **kw: c(
            f, *args, **{**kw, "hot": False}
        )
    try:
        yield
    finally:
        Problem.staged_objective = staged
        for module, compile_function in originals.items():
            module.compile_function = compile_function


def children_cpu_s() -> float:
    """CPU seconds (user + system) of this process's finished children: the compilers."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def compile_records(rig) -> dict:
    """The build's compile record: total seconds, and per function outcome, flags, seconds."""
    records = rig.build["compiled"]
    return {
        "build_s": rig.build["build_s"],
        "compile_s": sum(r["seconds"] for r in records if r["outcome"] == "compiled"),
        "functions": records,
    }


def sx_counts(rig) -> dict:
    """SX instructions: the plant's dynamics, the NMPC's prediction step, the per-stage
    function of one RTI iteration (prediction step, Jacobians, residual rows), the cost
    inlined over the horizon and the stage of the objective evaluated stage by stage, the
    whole iteration as it runs (N stages, and the objective at the new point), the EKF
    step, the momentum observer's sample, the gain search's replay."""
    nmpc = rig.controller.unwrapped
    problem = nmpc.problem(nmpc.optimizer.uses)
    stages = [f for f in problem.gauss_newton.find_functions() if f.is_a("SXFunction")]
    stage = max(f.n_instructions() for f in stages)
    horizon = nmpc.settings_.horizon
    counts = {
        "dynamics": int(rig.plant.rhs_function.n_instructions()),
        "prediction_step": int(nmpc.predictor.function.n_instructions()),
        "rti_stage": int(stage),
        "cost": int(problem.cost.n_instructions()),
        "horizon": horizon,
    }
    objective = problem.staged_objective  # the RTI's: an MX function of N stage calls
    if objective.is_a("MXFunction"):
        counts["objective_stage"] = int(codegen.largest_body(objective))
        counts["rti_iteration"] = horizon * (stage + counts["objective_stage"])
    else:  # the objective inlined
        counts["rti_iteration"] = horizon * stage + counts["cost"]
    for layer in layers(rig.controller):
        estimator = getattr(layer, "estimator", None)
        if estimator is not None and hasattr(estimator, "_build_step"):
            counts["ekf_step"] = int(estimator._build_step().n_instructions())
        diagnoser = getattr(layer, "diagnoser", None)
        if diagnoser is not None and hasattr(diagnoser, "_build_replay"):
            replay = diagnoser._build_replay()
            counts["replay"] = max(
                int(f.n_instructions())
                for f in [replay, *replay.find_functions()]
                if f.is_a("SXFunction")
            )
        if diagnoser is not None and hasattr(diagnoser, "_build_sample"):
            substeps = diagnoser.settings.n_substeps or rig.plant.n_substeps
            counts["momentum_sample"] = int(diagnoser._build_sample(substeps).n_instructions())
    return counts


def _cpu_us(call, repeats: int = 5, calls: int = 20) -> float:
    """CPU time of ``call()``, us: the fastest of ``repeats`` means over ``calls`` calls."""
    best = np.inf
    for _ in range(repeats):
        start = time.thread_time()
        for _ in range(calls):
            call()
        best = min(best, (time.thread_time() - start) / calls)
    return float(best * 1e6)


def part_times(rig) -> dict:
    """CPU time per call, us, of the compiled parts of one control step, on the arguments
    of the run's last step (each part's own buffered call): the RTI iteration (one CasADi
    call: linearization, QP, cost at the step), the cost alone, the EKF step and the gain
    search's replay of its candidates."""
    out = {}
    for layer in layers(rig.controller):
        solver = getattr(layer, "solver_", None)
        if solver is not None and hasattr(solver, "iteration_"):
            out["rti_iteration"] = _cpu_us(solver._eval)
            out["cost"] = _cpu_us(solver._cost_eval)
        estimator = getattr(layer, "estimator", None)
        if estimator is not None and hasattr(estimator, "_evaluate"):
            out["ekf_step"] = _cpu_us(estimator._evaluate)
        diagnoser = getattr(layer, "diagnoser", None)
        if diagnoser is not None and getattr(diagnoser, "replay_function_", None) is not None:
            out["replay"] = _cpu_us(diagnoser._replay_eval)
        for name in ("sample_function", "momentum_function"):  # the momentum observer's
            function = getattr(diagnoser, name, None)
            if function is not None:
                args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
                out[f"momentum_{name.split('_')[0]}"] = _cpu_us(lambda f=function, a=args: f(*a))
    return out


MS = {"formulation": "multiple_shooting"}
"""The ``rti:`` block of the multiple-shooting variant."""


def same_values(result, other) -> dict:
    """How far ``other`` run is from ``result``: the largest relative difference of the
    applied torques (over the run), of chi and of the identified gains (the last step)."""
    a, b = np.asarray(result.inputs), np.asarray(other.inputs)
    scale = max(float(np.max(np.abs(a))), 1e-300)
    chi = [float(np.nansum([np.nansum(v) for v in r.metrics()["chi"].values()]))
           for r in (result, other)]  # fmt: skip
    gains = [np.array([g[-1] for _, g in sorted(r.identified_gains().items())])
             for r in (result, other)]  # fmt: skip
    return {
        "inputs": float(np.max(np.abs(a - b)) / scale),
        "chi": abs(chi[1] - chi[0]) / abs(chi[0]),
        "gains": float(np.max(np.abs(gains[1] - gains[0]) / np.abs(gains[0]))),
    }


def identification(result, faulted: int, dt: float) -> dict:
    """The gains the adaptive decorator planned with: final (mean of the last second), the
    largest |g - 1| over the run per joint, the joints that moved, the alarms."""
    gains = result.identified_gains()
    last = max(1, int(round(1.0 / dt)))
    final = {a: float(np.mean(g[-last:])) for a, g in gains.items()}
    moved = sorted(a for a, g in final.items() if abs(g - 1) > MOVED)
    alarms = [e for e in result.events if e.get("type") == "fault_alarm"]
    return {
        "final_gains": [round(final[a], 4) for a in sorted(final)],
        "largest_deviation": [round(float(np.max(np.abs(gains[a] - 1))), 4) for a in sorted(gains)],
        "moved": moved,
        "faulted": faulted,
        "only_faulted": moved == [faulted],
        "alarms": [(int(e["actuator"]), float(e["time"])) for e in alarms],
    }


def run(rig, duration: float) -> tuple[dict, object]:
    """Run the rig; the step's wall time (``step_ms``) and its CPU time (``cpu_ms``: this
    thread's, :func:`time.thread_time`, which does not count the time other processes
    hold the core: what the step costs on a core of its own)."""
    step, cpu = rig.controller.step, []

    def timed(*args, **kwargs):
        start = time.thread_time()
        out = step(*args, **kwargs)
        cpu.append(time.thread_time() - start)
        return out

    rig.controller.step = timed  # this rig only, for this run
    try:
        result = run_closed_loop(rig, duration)
    finally:
        del rig.controller.step
    steps = np.asarray(result.stats["step_time"], float)
    chi = float(np.nansum([np.nansum(v) for v in result.metrics()["chi"].values()]))
    row = {
        "steps": int(steps.size),
        "step_ms": stats_ms(steps),
        "cpu_ms": stats_ms(np.asarray(cpu)),
        "over_dt": int(np.sum(steps > rig.plant.dt)),  # steps longer than the sample
        "cpu_over_dt": int(np.sum(np.asarray(cpu) > rig.plant.dt)),
        "failures": int(np.sum(~np.asarray(result.stats["success"], bool))),
        "chi": chi,
        "final_error_deg": float(
            np.rad2deg(np.abs(result.references[-1] - result.outputs[-1])).max()
        ),
    }
    return row, result


def variant_row(
    arm: str, config, duration: float, result, base: dict, label: str, build=None
) -> dict:
    """Build ``config`` within ``build`` (a context that changes how it is built, if given; its
    compile record, the compiler's CPU and the SX counts), run it, and compare it with the
    shipped ``rti`` run (``result``, its row ``base``); printed as ``label``."""
    cpu = children_cpu_s()
    with build or nullcontext():
        rig = assemble(config)
        entry = {"compiled": compile_records(rig)}
        if build is not None:  # the shipped config built another way: its SX counts
            entry["sx"] = sx_counts(rig)
    entry["compiled"]["compiler_cpu_s"] = children_cpu_s() - cpu
    run_row, variant_result = run(rig, duration)
    entry.update(run_row)
    entry["identification"] = identification(variant_result, ARMS[arm]["fault"], rig.plant.dt)
    entry["part_us"] = part_times(rig)
    entry["same_as_rti"] = same_values(result, variant_result)
    _print_variant(arm, label, entry, base)
    _print_identification(entry["identification"])
    parts = {k: round(v, 1) for k, v in entry["part_us"].items()}
    print(
        f"    same run as rti: {entry['same_as_rti']}; SX {entry.get('sx')}; CPU per call, "
        f"us {parts}",
        flush=True,
    )
    return entry


def bench_arm(
    arm: str, duration: float, vm_steps: int, cache: Path, options: dict, variants: bool = True
) -> dict:
    os.environ["FTNMPC_CACHE"] = str(cache)
    config = make_config(arm, duration, options=options)
    start = time.perf_counter()
    build_plant(
        config.plant, config.faults, config.base_dir
    )  # parse the URDF, build the dynamics and the plant's step
    load_s = time.perf_counter() - start
    start, cpu = time.perf_counter(), children_cpu_s()
    first = assemble(config)  # a fresh cache: every function compiled
    row = {"load_s": load_s, "first_build": compile_records(first)}
    row["first_build"]["wall_s"] = time.perf_counter() - start
    row["first_build"]["compiler_cpu_s"] = children_cpu_s() - cpu
    del first
    rig = assemble(config)  # the same functions again, from the cache
    row["cached_build"] = compile_records(rig)
    dt = rig.plant.dt
    row["dt_ms"] = dt * 1e3
    row["n_joints"] = rig.plant.n_u
    row["sx"] = sx_counts(rig)
    row["rti"], result = run(rig, duration)
    row["rti"]["identification"] = identification(result, ARMS[arm]["fault"], dt)
    row["part_us"] = part_times(rig)
    compiled_steps = np.asarray(result.stats["step_time"], float)
    _print_arm(arm, row)

    # the builds before, in this run: the ratios are the measurement
    row["rti_previous"] = variant_row(
        arm, config, duration, result, row["rti"],
        "rti as before (every state's sensitivity, -O0)", previous_rti(),
    )  # fmt: skip
    row["rti_per_sample_o0"] = variant_row(
        arm, config, duration, result, row["rti"],
        "rti, the EKF step and momentum sample at -O0, the objective inlined", per_sample_o0(),
    )  # fmt: skip
    if not variants:
        return row

    shooting = make_config(arm, duration, options={**options, "optimizer": MS})
    row["rti_multiple_shooting"] = variant_row(
        arm, shooting, duration, result, row["rti"], "rti, multiple shooting (HPIPM)"
    )

    sqp = assemble(make_config(arm, duration, optimizer="sqp", options=options))
    row["sqp"], sqp_result = run(sqp, duration)
    row["sqp"]["build_s"] = sqp.build["build_s"]
    row["sqp"]["identification"] = identification(sqp_result, ARMS[arm]["fault"], dt)
    _print_variant(arm, "sqp", row["sqp"], row["rti"])
    _print_identification(row["sqp"]["identification"])

    main = options.get("diagnoser") or ARMS[arm]["diagnoser"]
    other = "momentum" if main == "search" else "search"
    variant = assemble(make_config(arm, duration, options={**options, "diagnoser": other}))
    row[f"rti_{other}"], other_result = run(variant, duration)
    row[f"rti_{other}"]["build_s"] = variant.build["build_s"]
    row[f"rti_{other}"]["compiled"] = compile_records(variant)
    row[f"rti_{other}"]["identification"] = identification(other_result, ARMS[arm]["fault"], dt)
    _print_variant(arm, f"rti, adaptive with {other}", row[f"rti_{other}"], row["rti"])
    _print_identification(row[f"rti_{other}"]["identification"])

    readings = {**options, "diagnoser": "momentum", "identification": "readings"}
    readings["fit_steps_per_sample"] = FIT_STEPS
    row["rti_momentum_readings"] = variant_row(
        arm,
        make_config(arm, duration, options=readings),
        duration,
        result,
        row["rti"],
        "rti, the momentum's gain fitted to the readings",
    )

    if ARMS[arm]["plant"] is not None and options.get("momentum_substeps"):
        plants = {**options, "momentum_substeps": None}  # the momentum on the plant's steps
        row["rti_momentum_plant_substeps"] = variant_row(
            arm,
            make_config(arm, duration, options=plants),
            duration,
            result,
            row["rti"],
            "rti, the momentum on the plant's sub-steps",
        )

    vm_duration = vm_steps * dt
    vm = assemble(make_config(arm, vm_duration, compile_=False, options=options))
    row["rti_vm"], _ = run(vm, vm_duration)
    same = stats_ms(compiled_steps[:vm_steps])
    row["rti_vm"]["compiled_same_steps_ms"] = same
    row["rti_vm"]["ratio_to_compiled"] = {
        k: row["rti_vm"]["step_ms"][k] / same[k] for k in ("median", "p99", "max")
    }
    _print_variant(arm, f"rti on the VM, first {vm_steps} steps", row["rti_vm"], {"step_ms": same})
    return row


def _print_arm(arm: str, row: dict) -> None:
    first, cached, s = row["first_build"], row["cached_build"], row["rti"]
    step, ident = s["step_ms"], s["identification"]
    print(
        f"{arm}: {row['n_joints']} joints, dt {row['dt_ms']:.0f} ms, load {row['load_s']:.2f} s; "
        f"compile {first['compile_s']:.1f} s (the compiler's CPU {first['compiler_cpu_s']:.1f} s; "
        f"build {first['build_s']:.1f} s; from the cache {cached['build_s']:.1f} s)",
        flush=True,
    )
    for r in first["functions"]:
        print(
            f"    {r['function']:22s} {r['outcome']:9s} {r.get('flags', ''):4s} "
            f"{r['seconds']:6.1f} s"
        )
    print(
        f"  rti: step median {step['median']:.3f}  p99 {step['p99']:.3f}  max {step['max']:.2f} ms "
        f"(sample {row['dt_ms']:.0f} ms; {s['over_dt']} of {s['steps']} steps over it)  failures "
        f"{s['failures']}  chi {s['chi']:.5f}",
        flush=True,
    )
    cpu = s["cpu_ms"]
    print(
        f"       CPU median {cpu['median']:.3f}  p99 {cpu['p99']:.3f}  max {cpu['max']:.2f} ms "
        f"({s['cpu_over_dt']} steps over the sample)",
        flush=True,
    )
    _print_identification(ident)
    print(f"  SX instructions {row['sx']}", flush=True)
    print(
        f"  CPU per call, us { ({k: round(v, 1) for k, v in row['part_us'].items()}) }", flush=True
    )


def _print_identification(ident: dict) -> None:
    print(
        f"    identified gains {ident['final_gains']} "
        f"(largest |g - 1| {ident['largest_deviation']}); "
        f"moved {ident['moved']}, faulted {ident['faulted']}: only the faulted one "
        f"{ident['only_faulted']}; alarms {ident['alarms']}",
        flush=True,
    )


def _print_variant(arm: str, label: str, row: dict, base: dict) -> None:
    step, ref = row["step_ms"], base["step_ms"]
    print(
        f"  {label}: step median {step['median']:.3f}  p99 {step['p99']:.3f}  max "
        f"{step['max']:.2f} ms (x compiled rti: {step['median'] / ref['median']:.2f} / "
        f"{step['p99'] / ref['p99']:.2f} / {step['max'] / ref['max']:.2f})  failures "
        f"{row['failures']}  chi {row['chi']:.5f}",
        flush=True,
    )
    if "cpu_ms" in base:
        cpu, ref = row["cpu_ms"], base["cpu_ms"]
        print(
            f"      CPU median {cpu['median']:.3f}  p99 {cpu['p99']:.3f}  max {cpu['max']:.2f} ms "
            f"(x compiled rti: {cpu['median'] / ref['median']:.2f} / "
            f"{cpu['p99'] / ref['p99']:.2f} / {cpu['max'] / ref['max']:.2f})",
            flush=True,
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=6.0, help="s per arm and optimizer")
    parser.add_argument("--vm-steps", type=int, default=20, help="steps of the VM variant")
    parser.add_argument("--arms", nargs="*", default=list(ARMS), choices=list(ARMS))
    parser.add_argument(
        "--reuse-cache",
        action="store_true",
        help="build in the user's compile cache (the first build may then find its functions)",
    )
    parser.add_argument(
        "--substeps", type=int, default=1, help="RK4 sub-steps of the URDF arms' predictor"
    )
    parser.add_argument(
        "--diagnoser",
        default=None,
        help="the adaptive wrapper's diagnoser on every arm (default: search on the 2-DOF arm, "
        "momentum on the URDF arms)",
    )
    parser.add_argument(
        "--momentum-substeps",
        type=int,
        default=1,
        help="RK4 sub-steps of the URDF arms' momentum observer's model (0: the plant's)",
    )
    parser.add_argument("--skip-variants", action="store_true", help="the rti rows only")
    parser.add_argument(
        "--large-flags",
        default=None,
        help="compiler flags of the functions above codegen.LARGE_INSTRUCTIONS instead of "
        "codegen.LARGE_FLAGS (-O0), e.g. -Og: faster code, longer compile",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    out = {"versions": versions(), "load_average": os.getloadavg(), "arms": {}}
    out["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    if args.large_flags:
        codegen.LARGE_FLAGS = tuple(args.large_flags.split())  # read by compile_function

    with tempfile.TemporaryDirectory(prefix="bench-robots-") as fresh:
        for arm in args.arms:
            cache = codegen.cache_dir() if args.reuse_cache else Path(fresh) / arm
            options = {
                "substeps": args.substeps,
                "diagnoser": args.diagnoser,
                "momentum_substeps": args.momentum_substeps or None,
            }
            out["arms"][arm] = bench_arm(
                arm, args.duration, args.vm_steps, cache, options, not args.skip_variants
            )
    out["load_average_end"] = os.getloadavg()
    out["settings"] = {
        "duration_s": args.duration,
        "vm_steps": args.vm_steps,
        "substeps": args.substeps,
        "diagnoser": args.diagnoser,
        "momentum_substeps": args.momentum_substeps,
        "large_flags": " ".join(codegen.LARGE_FLAGS),
        "hot_flags": " ".join(codegen.HOT_FLAGS),
    }
    if args.out:
        write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
