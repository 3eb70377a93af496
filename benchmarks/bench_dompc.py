"""do-mpc against the toolbox's NMPC on the paper arm, in one process.

The same plant, reference, fault and loop (:func:`toolbox.experiment.run_closed_loop`),
the same discrete prediction model (the analytic predictor's RK4 step) and the same
weights and bounds; the controllers differ:

- ``rti`` and ``sqp``: the toolbox's NMPC as ``examples/configs/nominal_fault_sqp.yaml``
  configures it (compiled), with its parallel reference model and offset correction;
  ``rti+adaptive``: the same with the adaptive wrapper (the gain search, both actuators).
- ``do-mpc``: do-mpc's MPC on a discrete model, IPOPT (MUMPS), the NLP compiled to C
  (``compile_nlp``), warm-started by do-mpc from its previous solution. Its cost is the
  toolbox's: tracking (deg) and the prediction's per-step change (rad) at every
  predicted step, and the input moves (N m) as do-mpc's ``rterm``. The torque and move
  bounds hold (the held input is a model state, so that a move is ``u - u_prev``). Two
  things do-mpc's template does not offer: a control horizon shorter than the prediction
  horizon (do-mpc moves at every one of the 15 steps, the toolbox at 6), and the paper's
  offset correction (do-mpc predicts from the measured state with the healthy model).

Per controller and profile (the paper's 40 s with the 50 % tau1 loss at 8 s, and the same
without the fault): the wall time of a whole control step (median, p99, max, ms), its
ratio to ``rti``'s in the same run, do-mpc's build and compile time, and chi (sum over
intervals and angles, rad^2). do-mpc is an optional dependency of this benchmark only
(``pip install -e ".[bench]"``).

Usage::

    PYTHONPATH=. python benchmarks/bench_dompc.py [--duration 40] [--out bench_dompc.json]
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import io
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_nmpc import stats_ms  # noqa: E402

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.controllers.base import Controller, Solution  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop, versions  # noqa: E402
from toolbox.io import write_json  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "examples/configs/nominal_fault_sqp.yaml"


class DoMpc(Controller):
    """do-mpc's MPC as a toolbox controller, on an NMPC's predictor, weights and bounds.

    Parameters
    ----------
    nmpc : NMPC
        Gives the predictor (``function(x, u, p)``), the sized settings (horizon,
        weights, units, bounds), ``output_index`` and ``dt``.
    compile : bool
        Compile do-mpc's NLP to C with gcc (in a scratch folder).

    do-mpc keeps its own warm start (its previous solution and input): :meth:`solve`
    advances it, so this adapter serves a loop that commits every solve, as
    :func:`run_closed_loop` does.
    """

    def __init__(self, nmpc, compile: bool = True):
        import do_mpc

        s = nmpc.settings_
        self.predictor, self.dt, self.output_index = nmpc.predictor, nmpc.dt, nmpc.output_index
        self.preview = nmpc.preview  # the reference's future samples, as the NMPC sees them
        self._params = np.asarray(nmpc.model_params(), float)
        n_x, n_u = self.predictor.n_x, self.predictor.n_u
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", (n_x, 1))
        held = model.set_variable("_x", "u_prev", (n_u, 1))
        u = model.set_variable("_u", "u", (n_u, 1))
        ref = model.set_variable("_tvp", "ref", (len(self.output_index), 1))
        gain = model.set_variable("_tvp", "gain", (self.predictor.n_p, 1))
        x_next = self.predictor.function(x, u, gain)
        model.set_rhs("x", x_next)
        model.set_rhs("u_prev", u)
        q, q_next = x[list(self.output_index)], x_next[list(self.output_index)]
        track = 180 / np.pi if s.tracking_unit == "deg" else 1.0
        change = 180 / np.pi if s.change_unit == "deg" else 1.0
        tracking = ca.sumsqr(ca.sqrt(ca.DM(s.tracking_weights)) * track * (q - ref))
        changes = ca.sumsqr(ca.sqrt(ca.DM(s.change_weights)) * change * (q_next - q))
        model.set_expression("stage", tracking + changes)
        model.set_expression("terminal", tracking)
        model.set_expression("move", u - held)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = s.horizon
        mpc.settings.t_step = self.dt
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        mpc.set_objective(lterm=model.aux["stage"], mterm=model.aux["terminal"])
        mpc.set_rterm(u=np.asarray(s.move_weights, float))
        mpc.bounds["lower", "_u", "u"] = np.asarray(s.torque_min, float)
        mpc.bounds["upper", "_u", "u"] = np.asarray(s.torque_max, float)
        move_max = np.asarray(s.move_max, float)
        mpc.set_nl_cons("move_up", model.aux["move"], ub=move_max)
        mpc.set_nl_cons("move_down", -model.aux["move"], ub=move_max)
        template = mpc.get_tvp_template()

        def tvp(_t):  # stage k tracks r(t + k): the previewed rows, then the last one held
            for k in range(s.horizon + 1):
                template["_tvp", k, "ref"] = self._ref[min(k, len(self._ref) - 1)]
                template["_tvp", k, "gain"] = self._params
            return template

        self._ref = np.zeros((1, len(self.output_index)))
        mpc.set_tvp_fun(tvp)
        start = time.perf_counter()
        with _quiet():
            mpc.setup()
        self.setup_s = time.perf_counter() - start
        self.compile_s = 0.0
        if compile:
            start = time.perf_counter()
            library = compiled_nlp(mpc.S)
            mpc.S = ca.nlpsol("solver_compiled", "ipopt", str(library), mpc.settings.nlpsol_opts)
            self.compile_s = time.perf_counter() - start
        self._mpc, self._n_u = mpc, n_u

    def reset(self, x0, u0=None) -> None:
        u0 = np.zeros(self._n_u) if u0 is None else np.asarray(u0, float)
        state = np.concatenate([np.asarray(x0, float), u0])
        self._mpc.reset_history()
        self._mpc.x0 = state
        self._mpc.u0 = u0
        self._mpc.set_initial_guess()
        self._held = u0

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        self._ref = np.asarray(ref, float)[:, : len(self.output_index)]
        self._params = np.asarray(params, float)
        start = time.perf_counter()
        with _quiet():
            u = np.asarray(self._mpc.make_step(np.concatenate([x, self._held]))).ravel()
        stats = self._mpc.solver_stats
        return Solution(
            u=u,
            params=self._params,
            success=bool(stats["success"]),
            status=str(stats["return_status"]),
            n_evals=int(stats.get("iter_count", 0)),
            solve_time=time.perf_counter() - start,
        )

    def commit(self, solution: Solution) -> np.ndarray:
        self._held = solution.u
        return solution.u

    def model_params(self) -> np.ndarray:
        return self._params.copy()

    def __repr__(self) -> str:
        return f"DoMpc(N={self._mpc.settings.n_horizon})"


def compiled_nlp(solver) -> Path:
    """The shared library of ``solver``'s NLP, as do-mpc's ``compile_nlp`` makes it (its C
    code, ``gcc -fPIC -shared -O1``), cached under the system's temporary folder by the
    hash of the code (do-mpc 5.1.2's own ``compile_nlp`` fails on a missing import)."""
    cache = Path(tempfile.gettempdir()) / "ftnmpc-dompc"
    cache.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as scratch:
        source = Path(scratch) / "nlp.c"
        here = os.getcwd()
        try:
            os.chdir(scratch)
            solver.generate_dependencies("nlp.c")
        finally:
            os.chdir(here)
        library = cache / f"nlp-{hashlib.sha256(source.read_bytes()).hexdigest()[:16]}.so"
        if not library.is_file():
            built = Path(scratch) / "nlp.so"
            subprocess.run(
                ["gcc", "-fPIC", "-shared", "-O1", str(source), "-o", str(built)], check=True
            )
            os.replace(built, library)
    return library


@contextlib.contextmanager
def _quiet():
    """do-mpc and IPOPT print banners and warnings per setup and solve: kept off the table."""
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def run(label: str, config: ExperimentConfig, controller=None) -> dict:
    """One closed loop: step-time stats, failures and chi (rad^2)."""
    rig = assemble(config, controller=controller)
    result = run_closed_loop(rig, config.duration)
    steps = np.asarray(result.stats["step_time"], float)
    chi = float(np.nansum([np.nansum(v) for v in result.metrics()["chi"].values()]))
    row = {
        "controller": repr(rig.controller),
        "build_s": rig.build["build_s"],
        "step_ms": stats_ms(steps),
        "failures": int(np.sum(~np.asarray(result.stats["success"], bool))),
        "chi": chi,
    }
    p = row["step_ms"]
    print(
        f"{label:22s} step median {p['median']:8.3f}  p99 {p['p99']:8.2f}  max {p['max']:8.2f} ms"
        f"  not converged {row['failures']:4d}  chi {chi:9.4f}",
        flush=True,
    )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="simulated s per run")
    parser.add_argument("--out", default=str(Path(__file__).with_name("bench_dompc.json")))
    args = parser.parse_args()
    if importlib.util.find_spec("do_mpc") is None:
        sys.exit('bench_dompc: do-mpc is not installed (pip install -e ".[bench]")')
    base = ExperimentConfig.from_yaml(CONFIG).to_dict()
    base["duration"] = args.duration
    rows: dict = {}
    for profile, faults in (("fault", base["faults"]), ("no fault", [])):
        data = {**base, "faults": faults}
        for optimizer in ("rti", "sqp"):
            data["controller"] = {**base["controller"], "optimizer": optimizer}
            config = ExperimentConfig.from_dict(data)
            rows[f"{optimizer}/{profile}"] = run(f"{optimizer}/{profile}", config)
        adaptive = [{"type": "adaptive", "actuators": [0, 1]}]
        data["controller"] = {**base["controller"], "optimizer": "rti", "wrappers": adaptive}
        config = ExperimentConfig.from_dict(data)
        rows[f"rti+adaptive/{profile}"] = run(f"rti+adaptive/{profile}", config)
        data["controller"] = {**base["controller"], "optimizer": "sqp"}
        config = ExperimentConfig.from_dict(data)
        nmpc = assemble(config).controller.unwrapped
        dompc = DoMpc(nmpc)
        rows[f"do-mpc/{profile}"] = run(f"do-mpc/{profile}", config, controller=dompc)
        rows[f"do-mpc/{profile}"].update(setup_s=dompc.setup_s, compile_s=dompc.compile_s)
        print(
            f"  do-mpc setup {dompc.setup_s:.1f} s, "
            f"NLP compiled (or from the cache) in {dompc.compile_s:.1f} s"
        )
        base_step = rows[f"rti/{profile}"]["step_ms"]
        for label in ("sqp", "rti+adaptive", "do-mpc"):
            step = rows[f"{label}/{profile}"]["step_ms"]
            ratio = {k: step[k] / base_step[k] for k in ("median", "p99", "max")}
            rows[f"{label}/{profile}"]["ratio_to_rti"] = ratio
            print(
                f"  {label}/{profile} / rti: median {ratio['median']:6.1f}x  "
                f"p99 {ratio['p99']:6.1f}x  max {ratio['max']:6.1f}x"
            )
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    write_json(Path(args.out), {"duration_s": args.duration, "load_average": load,
                                "versions": versions(), "rows": rows})  # fmt: skip
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
