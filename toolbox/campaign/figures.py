"""Campaign figures on :class:`matplotlib.figure.Figure` (no pyplot, no backend chosen)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from toolbox.campaign.store import write_bytes
from toolbox.campaign.summary import chi_sum, scenario_key
from toolbox.plotting import plain_log_axis

MAX_LEVELS = 12


def box_plot(records, variants) -> Figure:
    """chi sum (rad^2, log scale) per variant over the scenarios."""
    data = [
        [chi_sum(r["metrics"]) for r in records if r["variant"] == v and r["metrics"] is not None]
        for v in variants
    ]
    fig = Figure(figsize=(1.6 + 1.4 * len(variants), 4), layout="constrained")
    ax = fig.add_subplot()
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(variants) + 1), list(variants))
    plain_log_axis(ax.yaxis)
    ax.set_ylabel("chi summed over intervals and angles (rad$^2$)")
    ax.set_title(f"chi per variant ({sum(map(len, data))} runs)")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def heat_axes(records) -> list[str]:
    """Swept keys with 2 to MAX_LEVELS distinct values among the runs, in sweep order."""
    keys: dict[str, set] = {}
    for r in records:
        for k, v in r["scenario"].items():
            keys.setdefault(k, set()).add(v)
    return [k for k, values in keys.items() if 2 <= len(values) <= MAX_LEVELS]


def heat_maps(records, variants, x: str, y: str) -> Figure:
    """Mean chi sum over swept axes ``x`` and ``y`` per variant, and its difference to the first.

    Each cell is the mean over its runs (other swept axes are averaged over, as the
    title says). The variants share one colour scale; the second row shows each
    variant's mean of the paired differences to the reference variant (negative:
    better), on one symmetric scale.
    """
    done = [r for r in records if r["metrics"] is not None and x in r["scenario"]]
    done = [r for r in done if y in r["scenario"]]
    xs = sorted({r["scenario"][x] for r in done})
    ys = sorted({r["scenario"][y] for r in done})
    ref = "nominal" if "nominal" in variants else variants[0]
    others = [v for v in variants if v != ref]
    rows = 2 if others else 1
    fig = Figure(figsize=(0.9 + 3.3 * len(variants), 0.6 + 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, len(variants), squeeze=False)
    ref_by = {scenario_key(r): chi_sum(r["metrics"]) for r in done if r["variant"] == ref}
    means = {
        v: _cell_means([r for r in done if r["variant"] == v], x, y, xs, ys, chi_sum_of)
        for v in variants
    }

    def diff(r):
        base = ref_by.get(scenario_key(r))
        return None if base is None else chi_sum(r["metrics"]) - base

    diffs = {
        v: _cell_means([r for r in done if r["variant"] == v], x, y, xs, ys, diff) for v in others
    }
    scale = _finite(means.values())
    image = None
    for j, v in enumerate(variants):
        image = _draw(axes[0, j], means[v], xs, ys, x, y, v, "viridis", (scale.min(), scale.max()))
    fig.colorbar(image, ax=axes[0, :].tolist(), shrink=0.85, label="mean chi sum (rad$^2$)")
    if rows == 2:
        span = np.abs(_finite(diffs.values())).max()
        for j, v in enumerate(variants):
            if v == ref:
                axes[1, j].set_axis_off()
                continue
            image = _draw(
                axes[1, j], diffs[v], xs, ys, x, y, f"{v} - {ref}", "RdBu_r", (-span, span)
            )
        fig.colorbar(image, ax=axes[1, :].tolist(), shrink=0.85, label="mean difference (rad$^2$)")
    per_cell = sorted({n for n in _cell_counts(done, x, y, variants[0]) if n})
    averaged = [k for k in heat_axes(done) if k not in (x, y)]
    over = f", averaged over {', '.join(axis_label(k) for k in averaged)}" if averaged else ""
    each = (
        "one run per cell"
        if per_cell == [1]
        else (f"mean over the {'/'.join(map(str, per_cell))} runs of each cell")
    )
    fig.suptitle(f"chi summed over intervals and angles: {each}{over}", fontsize="medium")
    return fig


def axis_label(key: str) -> str:
    """A readable name with its unit for a swept config key (the key itself if unknown)."""
    parts = key.split(".")
    if len(parts) == 3 and parts[0] == "faults" and parts[1].isdigit():
        which = "fault" if parts[1] == "0" else f"fault {int(parts[1]) + 1}"
        names = {
            "start_time": f"{which} onset (s)",
            "end_time": f"{which} end (s)",
            "gain": f"{which}: actuator effectiveness",
            "actuator": f"{which}: actuator",
            "duration": f"{which}: drift duration (s)",
            "torque": f"{which}: bias torque (N m)",
            "sensor": f"{which}: sensor",
            "offset": f"{which}: sensor offset",
            "rate": f"{which}: sensor drift rate (per s)",
            "joint": f"{which}: locked joint",
            "brake_time": f"{which}: brake time (s)",
        }
        return names.get(parts[2], key)
    names = {
        "duration": "run duration (s)",
        "controller.nmpc.horizon": "prediction horizon (samples)",
        "controller.nmpc.control_horizon": "control horizon (samples)",
        "controller.time_budget": "time budget (s)",
        "plant.dt": "sampling period (s)",
    }
    return names.get(key, key)


def tick_labels(key: str, values) -> list[str]:
    """Tick labels of a swept axis: actuators as tau1, tau2, ...; numbers in %g."""
    if key.startswith("faults.") and key.endswith(".actuator"):
        return [f"tau{int(v) + 1}" for v in values]
    return [f"{v:g}" if isinstance(v, float) else str(v) for v in values]


def chi_sum_of(record) -> float:
    """chi summed over intervals and outputs of one run record, rad^2."""
    return chi_sum(record["metrics"])


def gain_plot(records, variants) -> Figure | None:
    """Identified against true actuator gain at the end of each run: one panel per
    adaptive variant (at most four in a row, shared axes), one colour per actuator."""
    points = {}
    for r in records:
        ftc = (r["metrics"] or {}).get("ftc") or {}
        for a, g in (ftc.get("identified_gain") or {}).items():
            points.setdefault(r["variant"], {}).setdefault(int(a), []).append(
                (ftc["true_gain"][a], g)
            )
    if not points:
        return None
    shown = [v for v in variants if v in points]
    cols = min(4, len(shown))
    rows = -(-len(shown) // cols)
    fig = Figure(figsize=(0.4 + 2.9 * cols, 0.6 + 2.7 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)
    actuators = sorted({a for per in points.values() for a in per})
    colours = {a: f"C{k}" for k, a in enumerate(actuators)}
    for ax, variant in zip(axes.flat, shown, strict=False):
        for actuator, xy in sorted(points[variant].items()):
            xy = np.array(xy)
            ax.scatter(xy[:, 0], xy[:, 1], s=14, alpha=0.7, color=colours[actuator])
        ax.plot([0, 1.1], [0, 1.1], color="0.5", lw=0.8, ls="--")
        ax.set_title(variant, fontsize="medium")
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(shown) :]:
        ax.set_visible(False)
    for col in range(cols):  # the lowest panel of each column carries the x axis
        lowest = axes[(len(shown) - 1 - col) // cols, col]
        lowest.xaxis.set_tick_params(labelbottom=True)
        lowest.set_xlabel("true gain at the end")
    for ax in axes[:, 0]:
        ax.set_ylabel("identified gain at the end")
    handles = [
        Line2D([], [], ls="", marker="o", color=colours[a], label=f"tau{a + 1}") for a in actuators
    ]
    fig.legend(handles=handles, loc="outside upper center", ncols=len(actuators))
    return fig


def campaign_figures(records, variants) -> dict[str, Figure]:
    """Every figure the runs support: name -> Figure."""
    variants = list(variants)
    figures = {}
    if any(r["metrics"] is not None for r in records):
        figures["chi_box"] = box_plot(records, variants)
        axes = heat_axes(records)
        if len(axes) >= 2:
            figures["chi_heat"] = heat_maps(records, variants, axes[0], axes[1])
        gain = gain_plot(records, variants)
        if gain is not None:
            figures["identified_gain"] = gain
    return figures


def save_figures(figures: dict[str, Figure], folder: str | Path) -> list[Path]:
    """Write each figure as ``folder/<name>.png`` (through a temporary file)."""
    paths = []
    for name, fig in figures.items():
        path = Path(folder) / f"{name}.png"
        write_bytes(path, lambda f, fig=fig: fig.savefig(f, format="png", dpi=110))
        paths.append(path)
    return paths


def _cell_means(runs, x, y, xs, ys, value) -> np.ndarray:
    sums = np.zeros((len(ys), len(xs)))
    counts = np.zeros_like(sums)
    for r in runs:
        v = value(r)
        if v is None or not np.isfinite(v):
            continue
        i, j = ys.index(r["scenario"][y]), xs.index(r["scenario"][x])
        sums[i, j] += v
        counts[i, j] += 1
    with np.errstate(invalid="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def _finite(grids) -> np.ndarray:
    """Every finite value of the grids (one value, 1, if there is none)."""
    values = np.concatenate([np.ravel(g) for g in grids]) if grids else np.array([])
    values = values[np.isfinite(values)]
    return values if values.size else np.array([1.0])


def _cell_counts(runs, x, y, variant) -> list[int]:
    """Runs of ``variant`` per cell of the ``x``-``y`` grid."""
    cells: dict = {}
    for r in runs:
        if r["variant"] == variant:
            cell = (r["scenario"][x], r["scenario"][y])
            cells[cell] = cells.get(cell, 0) + 1
    return list(cells.values())


def _draw(ax, grid, xs, ys, x, y, title, cmap, limits):
    vmin, vmax = limits
    if vmin == vmax:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(xs)), tick_labels(x, xs))
    ax.set_yticks(range(len(ys)), tick_labels(y, ys))
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.set_title(title, fontsize="medium")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(grid[i, j]):
                r, g, b, _ = image.cmap(image.norm(grid[i, j]))
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5  # white text on dark cells
                color = "white" if dark else "black"
                ax.text(
                    j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize=7, color=color
                )
    return image
