"""Mutation testing of the core modules with mutmut, module by module, resumable.

Usage (from the repository root, with ``pip install -e ".[dev,mutation]"``)::

    python tools/mutation.py faults ftc          # test the mutants of these modules
    python tools/mutation.py --all               # every core module, smallest first
    python tools/mutation.py --report            # scores only, from what is stored
    python tools/mutation.py --survivors ftc     # the surviving mutants, with their diffs
    python tools/mutation.py --markdown          # the scores and equivalents for docs/testing.md
    python tools/mutation.py --sample 150 nmpc   # a fixed random sample of 150 of its mutants
    python tools/mutation.py optimizers.sqp:100 nmpc:50   # a sample size per module

A module too large to test whole in one sitting can be scored on a random sample
of its mutants (``--sample N``): the first N of the module's mutants in an order
shuffled by a seed taken from the module's name, so the same N gives the same
sample and a larger N extends it. The report then scores the sample only and gives
the score's 95 % Wilson interval: an estimate of the whole module's score.

mutmut's configuration is the ``[mutmut]`` section of ``setup.cfg``: the core
modules it mutates and the tests it may run. On its first run mutmut runs that
test selection once to learn which tests call which function; each mutant then
runs only the tests that call the mutated function, fastest first, until one
fails. Results are kept in ``mutants/`` (git-ignored): an interrupted run
resumes where it stopped, and a killed mutant is not run again, a surviving one
is (delete ``mutants/`` after the code moves to start over).

The score of a module is killed / (mutants - equivalent - not covered):
mutants that a timeout stopped count as killed; the equivalent mutants are
listed in ``tools/equivalent_mutants.txt`` (one name per line, ``#`` and the
reason after it); "no tests" mutants are in code that no selected test calls,
and are reported apart.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
EQUIVALENT = ROOT / "tools" / "equivalent_mutants.txt"

#: short name -> source file, smallest first (the order of --all)
MODULES = {
    "ftc": "toolbox/ftc.py",
    "store": "toolbox/campaign/store.py",
    "metrics": "toolbox/metrics.py",
    "offset_free": "toolbox/controllers/offset_free.py",
    "robust": "toolbox/controllers/robust.py",
    "summary": "toolbox/campaign/summary.py",
    "faults": "toolbox/models/faults.py",
    "measurement": "toolbox/measurement.py",
    "engine": "toolbox/campaign/engine.py",
    "ekf": "toolbox/estimators/ekf.py",
    "adaptive": "toolbox/controllers/adaptive.py",
    "diagnosers.cusum": "toolbox/diagnosers/cusum.py",
    "diagnosers.signature": "toolbox/diagnosers/signature.py",
    "diagnosers.search": "toolbox/diagnosers/search.py",
    "diagnosers.momentum": "toolbox/diagnosers/momentum.py",
    "diagnosers.lock": "toolbox/diagnosers/lock.py",
    "diagnosers.sensor": "toolbox/diagnosers/sensor.py",
    "joint_lock": "toolbox/models/joint_lock.py",
    "nmpc_problem": "toolbox/controllers/nmpc_problem.py",
    "optimizers.problem": "toolbox/controllers/optimizers/problem.py",
    "optimizers.base": "toolbox/controllers/optimizers/base.py",
    "optimizers.bobyqa": "toolbox/controllers/optimizers/bobyqa.py",
    "optimizers.ipopt": "toolbox/controllers/optimizers/ipopt.py",
    "optimizers.sqp": "toolbox/controllers/optimizers/sqp.py",
    "optimizers.rti": "toolbox/controllers/optimizers/rti.py",
    "optimizers.fatrop": "toolbox/controllers/optimizers/fatrop.py",
    "nmpc": "toolbox/controllers/nmpc.py",
}

KILLED = {1, 3, 36, 24, -24, 152, 255, -11, -9}  # a failing test, pytest's internal
# error, a timeout, a crash of the test process (SIGSEGV; SIGKILL after a timeout)
SURVIVED, NO_TESTS = {0}, {5, 33}


def prefix(module: str) -> str:
    """The mutant-name prefix of a module: its dotted path and a dot."""
    return MODULES[module].removesuffix(".py").replace("/", ".") + "."


def results(module: str) -> dict[str, int | None]:
    """Mutant name -> mutmut exit code (None: not tested yet), {} before the first run."""
    meta = MUTANTS / (MODULES[module] + ".meta")
    for _ in range(10):  # mutmut may be rewriting it
        if not meta.is_file():
            return {}
        try:
            return json.loads(meta.read_text())["exit_code_by_key"]
        except json.JSONDecodeError:
            time.sleep(0.2)
    raise RuntimeError(f"cannot read {meta}")


def equivalent() -> dict[str, str]:
    """Mutant name -> the reason it is equivalent (``tools/equivalent_mutants.txt``)."""
    out = {}
    for line in EQUIVALENT.read_text().splitlines() if EQUIVALENT.is_file() else []:
        name, _, reason = line.partition("#")
        if name.strip():
            out[name.strip()] = reason.strip()
    return out


def sample(module: str, names, size: int | None) -> list[str]:
    """The first ``size`` of ``module``'s mutants ``names`` in its fixed shuffled order
    (all: None), sorted."""
    names = sorted(names)
    if size is None or size >= len(names):
        return names
    random.Random(module).shuffle(names)
    return sorted(names[:size])


def wilson(killed: int, tested: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a proportion ``killed / tested``."""
    p = killed / tested
    centre = (p + z * z / (2 * tested)) / (1 + z * z / tested)
    half = z * math.sqrt(p * (1 - p) / tested + z * z / (4 * tested**2)) / (1 + z * z / tested)
    return centre - half, centre + half


def score(module: str, size: int | None = None) -> dict:
    """Counts and score of a module (or of its sample of ``size``) from the stored results."""
    every = results(module)
    codes = {k: every[k] for k in sample(module, every, size)}
    equiv = {k for k in equivalent() if k.startswith(prefix(module))}
    counted = {k: c for k, c in codes.items() if k not in equiv}
    killed = sum(c in KILLED for c in counted.values())
    survived = sorted(k for k, c in counted.items() if c in SURVIVED)
    no_tests = sorted(k for k, c in counted.items() if c in NO_TESTS)
    pending = sorted(k for k, c in counted.items() if c is None)
    other = sorted(
        k for k, c in counted.items() if c is not None and c not in KILLED | SURVIVED | NO_TESTS
    )
    tested = killed + len(survived) + len(other)
    sampled = len(codes) if len(codes) < len(every) else None
    return {
        "mutants": len(every),
        "sampled": sampled,
        "equivalent": len(equiv & set(codes)),
        "stale_equivalent": sorted(equiv - set(every)),
        "killed": killed,
        "survived": survived,
        "no_tests": no_tests,
        "pending": pending,
        "other": other,
        "score": killed / tested if tested else None,
        "interval": wilson(killed, tested) if tested and sampled else None,
    }


def to_test(module: str, codes: dict[str, int | None], size: int | None = None) -> list[str]:
    """The mutants of ``module`` (of its sample of ``size`` if given) to test, from its
    stored ``codes`` (:func:`results`): the untested ones (all, as a pattern, before the
    first run), and again those that survived or had no test (tests may have been added
    since), but for those listed as equivalent."""
    if not codes:
        return [prefix(module) + "*"]
    again, equiv = {None} | SURVIVED | NO_TESTS, equivalent()
    return [k for k in sample(module, codes, size) if codes[k] in again and k not in equiv]


def run(sizes: dict[str, int | None], max_children: int) -> int:
    """Test the mutants :func:`to_test` gives for each module of ``sizes`` (module -> its
    sample's size, None: all) in one mutmut run (it runs the whole test selection once
    first, so one run for all is faster)."""
    todo = []
    for module, size in sizes.items():
        codes = results(module)
        names = to_test(module, codes, size)
        if codes:
            print(f"{module}: {len(names) or 'no'} mutants to test", flush=True)
        else:
            # a sample needs the mutants' names, which the first run generates
            print(f"{module}: every mutant to test (the first run generates them)", flush=True)
        todo += names
    if not todo:
        return 0
    env = {**os.environ, "FTNMPC_COMPILE": "0"}
    command = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)]
    return subprocess.call(command + todo, cwd=ROOT, env=env)


def survivors(module: str, size: int | None = None) -> None:
    """Print each surviving mutant of ``module`` with its diff (``mutmut show``)."""
    for name in score(module, size)["survived"]:
        subprocess.call([sys.executable, "-m", "mutmut", "show", name], cwd=ROOT)


def percent(s: dict) -> str:
    """A score as text, with its 95 % interval when it is a sample's."""
    if s["score"] is None:
        return "-"
    if s["interval"] is None:
        return f"{100 * s['score']:.1f} %"
    low, high = s["interval"]
    return f"{100 * s['score']:.1f} % ({100 * low:.0f}-{100 * high:.0f} %)"


def report(sizes: dict[str, int | None]) -> None:
    print(
        f"{'module':20} {'mutants':>7} {'sample':>6} {'equiv':>5} {'killed':>6} {'surv':>5} "
        f"{'no test':>7} {'pending':>7}  score"
    )
    for module, size in sizes.items():
        s = score(module, size)
        if not s["mutants"]:
            print(f"{module:20} not run")
            continue
        print(
            f"{module:20} {s['mutants']:7} {s['sampled'] or 'all':>6} {s['equivalent']:5} "
            f"{s['killed']:6} {len(s['survived']):5} {len(s['no_tests']):7} "
            f"{len(s['pending']):7}  {percent(s)}"
        )
        for name in s["stale_equivalent"]:
            print(f"    listed as equivalent but no such mutant: {name}")
        for name in s["other"]:
            print(f"    {name}: exit code {results(module)[name]}")


def markdown(sizes: dict[str, int | None]) -> None:
    """The score table and the equivalent mutants, as docs/testing.md shows them."""
    print("| module | mutants | sample | equivalent | killed | survived | not covered | score |")
    print("|---|---|---|---|---|---|---|---|")
    for module, size in sizes.items():
        s = score(module, size)
        tested = s["sampled"] or s["mutants"]
        if not s["mutants"] or len(s["pending"]) == tested:
            print(f"| {module} | {s['mutants'] or '-'} | | | | | | not run |")
            continue
        if s["pending"]:
            print(
                f"| {module} | {s['mutants']} | | | | | | unfinished, {len(s['pending'])} to test |"
            )
            continue
        print(
            f"| {module} | {s['mutants']} | {s['sampled'] or 'all'} | {s['equivalent']} | "
            f"{s['killed']} | {len(s['survived'])} | {len(s['no_tests'])} | {percent(s)} |"
        )
    print()
    print("| mutant | why it is equivalent |")
    print("|---|---|")
    for name, reason in equivalent().items():
        print(f"| `{name}` | {reason} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"among: {', '.join(MODULES)}")
    parser.add_argument("--all", action="store_true", help="every core module, smallest first")
    parser.add_argument("--report", action="store_true", help="print the scores, run nothing")
    parser.add_argument("--survivors", action="store_true", help="show the surviving mutants")
    parser.add_argument("--markdown", action="store_true", help="scores and equivalents as tables")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutants (1)")
    parser.add_argument(
        "--sample", type=int, metavar="N", help="a fixed random sample of N mutants per module"
    )
    args = parser.parse_args(argv)
    if args.sample is not None and args.sample < 1:
        parser.error(f"--sample must be a positive number of mutants, got {args.sample}")
    sizes = {}
    for name in args.modules or list(MODULES):
        module, _, size = name.partition(":")
        if module not in MODULES:
            parser.error(f"unknown module {module!r}; known: {', '.join(MODULES)}")
        if size and not (size.isdigit() and int(size) >= 1):
            parser.error(f"{name}: the sample after the colon must be a positive number")
        sizes[module] = int(size) if size else args.sample
    if args.markdown:
        markdown(sizes)
        return 0
    if not (args.modules or args.all or args.report):
        parser.error("name the modules to test, or --all")
    if args.survivors:
        for module, size in sizes.items():
            survivors(module, size)
        return 0
    if not args.report:
        code = run(sizes, args.max_children)
        if code != 0:
            print(f"mutmut exited with {code}", file=sys.stderr)
            return code
    report(sizes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
