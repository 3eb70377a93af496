"""Chi and metric tables for any number of outputs and scoring intervals.

An *entry* is a metrics-like dict of one run: ``chi`` (output label -> one
value per interval, rad^2), ``step_time_ms`` (``median``, ``p90``, ``max``)
and optionally ``solver_failures`` (as :meth:`toolbox.result.Result.metrics`).
"""

from __future__ import annotations

from string import ascii_lowercase


def interval_letters(n: int) -> list[str]:
    """Names of ``n`` scoring intervals: a, b, ..., z, aa, ab, ..."""
    names = []
    for i in range(n):
        name, k = "", i + 1
        while k:
            k, r = divmod(k - 1, 26)
            name = ascii_lowercase[r] + name
        names.append(name)
    return names


def entry(metrics: dict, controller: str) -> dict:
    """The table entry of one run from its metrics and the controller's repr."""
    return {
        "controller": controller,
        "chi": metrics["chi"],
        "step_time_ms": metrics["step_time_ms"],
        "solver_failures": metrics["solver_failures"],
        "step_info": metrics.get("step_info"),
    }


def _outputs(entries: dict[str, dict]) -> list[str]:
    """Output labels of all entries, in first-seen order."""
    return list(dict.fromkeys(label for e in entries.values() for label in e["chi"]))


def _n_intervals(entries: dict[str, dict]) -> int:
    return max((len(v) for e in entries.values() for v in e["chi"].values()), default=0)


def _number(values, i: int, digits: int) -> str:
    if values is None or i >= len(values) or values[i] is None:
        return "-"
    return f"{values[i]:.{digits}f}"


def format_metrics(name: str, metrics: dict, steps: int | None = None) -> str:
    """A short text table: chi per output and interval (rad^2), step times (ms), and the
    control steps whose solve did not converge (of ``steps``, when given)."""
    letters = interval_letters(_n_intervals({name: metrics}))
    width = max([12] + [len(label) + 1 for label in metrics["chi"]])
    lines = [name, f"  {'chi (rad^2)':<{width}}" + "".join(f"{c:>9}" for c in letters)]
    for label, values in metrics["chi"].items():
        lines.append(
            f"  {label:<{width}}"
            + "".join(f"{_number(values, i, 3):>9}" for i in range(len(letters)))
        )
    st = metrics["step_time_ms"]
    lines.append(
        f"  step time ms: median {st['median']:.3f}  p90 {st['p90']:.3f}  max {st['max']:.3f}"
    )
    lines.append(f"  {not_converged(metrics.get('solver_failures', 0), steps)}")
    return "\n".join(lines)


def not_converged(failures: int, steps: int | None = None) -> str:
    """What ``solver_failures`` counts, in words: control steps whose solve stopped before
    its convergence test (iteration or evaluation cap, deadline); their best point found
    was applied."""
    of = f" of {steps}" if steps is not None else ""
    if not failures:
        return f"solves not converged: 0{of}"
    return (
        f"solves not converged: {failures}{of} (the best point found was applied; "
        "see docs/performance.md)"
    )


def chi_table(entries: dict[str, dict], reference: dict | None = None, digits: int = 2) -> str:
    """Markdown chi table (rad^2), one column per interval and output, with step-time medians.

    Parameters
    ----------
    entries : dict of str to dict
        Run name -> entry (see the module docstring).
    reference : dict of str to dict, optional
        Run name -> chi dict (output label -> values per interval) shown in
        brackets beside ours where it has a value (for example the paper's).
    digits : int
        Decimals of our values.
    """
    reference = reference or {}
    outputs = _outputs(entries)
    letters = interval_letters(_n_intervals(entries))
    columns = [(i, label) for i in range(len(letters)) for label in outputs]
    header = "| run | " + " | ".join(f"{label} ({letters[i]})" for i, label in columns)
    lines = [
        header + " | step ms (median) | failures |",
        "|---" * (len(columns) + 3) + "|",
    ]
    for name, e in entries.items():
        paper = reference.get(name, {})
        cells = []
        for i, label in columns:
            ours = _number(e["chi"].get(label), i, digits)
            theirs = paper.get(label)
            cells.append(f"{ours} [{theirs[i]}]" if theirs and i < len(theirs) else ours)
        median = e["step_time_ms"]["median"]
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {median:.3f} | {e.get('solver_failures', 0)} |"
        )
    return "\n".join(lines) + "\n"


def side_by_side_table(tables: dict[str, dict[str, dict]], row_label: str = "run") -> str:
    """Markdown table of the same runs under several variants (for example optimizers).

    ``tables``: variant -> run name -> entry. Per variant: chi summed over the
    intervals per output (rad^2), median / p90 step time (ms), solver failures.
    The rows are the runs of the first variant; ``row_label`` heads their column.
    """
    variants = list(tables)
    names = list(next(iter(tables.values()), {}))
    outputs = _outputs({f"{v}/{n}": e for v, t in tables.items() for n, e in t.items()})
    header = []
    for v in variants:
        header += [f"{v} chi {label}" for label in outputs] + [f"{v} step ms", f"{v} failures"]
    lines = [
        f"| {row_label} | " + " | ".join(header) + " |",
        "|---" * (1 + len(header)) + "|",
    ]
    for name in names:
        cells = []
        for v in variants:
            e = tables[v].get(name)
            if e is None:
                cells += ["-"] * (len(outputs) + 2)
                continue
            cells += [f"{sum(e['chi'][x]):.3f}" if x in e["chi"] else "-" for x in outputs]
            st = e["step_time_ms"]
            cells += [f"{st['median']:.3f} / {st['p90']:.3f}", str(e.get("solver_failures", 0))]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_failures(failures: dict[str, str]) -> str:
    """One line per failed run: ``toolbox: run NAME failed: ERROR``."""
    return "\n".join(f"toolbox: run {name} failed: {error}" for name, error in failures.items())


def one_line(error: BaseException | str, with_type: bool = True) -> str:
    """An error as one line: ``TypeName: message``, every run of whitespace in the
    message (newlines too) turned into one space.

    Parameters
    ----------
    error : exception or str
        The error, or a message (which has no type to name).
    with_type : bool
        Start with the exception's type name (``KeyError`` alone for an empty message).
    """
    message = " ".join(str(error).split())
    if not with_type or isinstance(error, str):
        return message
    name = type(error).__name__
    return f"{name}: {message}" if message else name
