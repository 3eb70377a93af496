"""Figures of closed-loop results, drawn on :class:`matplotlib.figure.Figure` objects.

No pyplot state and no backend is chosen: the figures save to files anywhere
(headless too) and leave the caller's backend (``plt.show()``, notebooks) alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib as mpl
import matplotlib.ticker as mticker
import numpy as np
from matplotlib.figure import Figure

from toolbox.ftc import tool_metrics
from toolbox.io import atomic_write
from toolbox.references import CartesianReference

OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}
"""Legend keywords that put it beside the axes, on the right, where it covers no data."""


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Save ``fig`` at 110 dpi, atomically (its folder created if missing); the format is
    the file's suffix (``.png``, ``.svg``, ...)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    atomic_write(path, lambda f: fig.savefig(f, format=fmt, dpi=110))
    return path


class PlainLogFormatter(mticker.LogFormatter):
    """Log-axis labels as plain numbers ("20", "0.5"), not "2x10^1"."""

    def _num_to_string(self, x, vmin, vmax):
        return f"{x:g}"


def plain_log_axis(axis) -> None:
    """Put ``axis`` (an ``ax.xaxis`` or ``ax.yaxis``) on a log scale labelled in plain numbers."""
    (axis.axes.set_xscale if axis is axis.axes.xaxis else axis.axes.set_yscale)("log")
    axis.set_major_formatter(PlainLogFormatter())
    axis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.4)))


def fault_times(result) -> list[float]:
    """Start times (s) of the faults a result ran with, within the run."""
    end = float(result.time[-1])
    return sorted({float(f.start_time) for f in result.facts.faults if f.start_time <= end})


def _label_fault(ax, tf: float) -> None:
    """Write "fault" at the top of ``ax`` at time ``tf`` (s), beside its fault line."""
    ax.annotate(
        "fault",
        (tf, 1.0),
        xycoords=("data", "axes fraction"),
        color="tab:red",
        fontsize=8,
        ha="left",
        va="bottom",
    )


def plot_result(result, path: str | Path | None = None, title: str | None = None) -> Figure:
    """Three panels: angles and references (deg), torques (N m), step time (ms)."""
    return plot_overlay({title or result.facts.name: result}, path=path, title=title)


def _rows(results: dict, panels: Sequence[str]) -> list[tuple[str, int]]:
    """(kind, index) per panel: one per output, per input, step time, per identified actuator."""
    first = next(iter(results.values()))
    rows = []
    n_y = len(first.facts.labels["outputs"])
    if "angles" in panels:
        rows += [("angle", i) for i in range(n_y)]
    if "velocities" in panels:
        rows += [("velocity", i) for i in range(n_y)]
    if "inputs" in panels:
        rows += [("input", i) for i in range(first.inputs.shape[1])]
    if "step_time" in panels:
        rows.append(("step_time", 0))
    if "gain" in panels:
        actuators = sorted({a for res in results.values() for a in res.identified_gains()})
        rows += [("gain", a) for a in actuators]
    return rows


def plot_overlay(
    results: dict,
    path: str | Path | None = None,
    title: str | None = None,
    panels: Sequence[str] = ("angles", "inputs", "step_time"),
) -> Figure:
    """Overlay several results (label -> Result) on shared panels; save if ``path``.

    ``panels``: any of ``angles`` (one panel per output, deg, with its
    reference), ``velocities`` (one per output, deg/s: the second half of a
    state ``[q, dq]``), ``inputs`` (one per input, N m), ``step_time`` (ms) and
    ``gain`` (one per identified actuator: identified vs true gain). The soft
    limits an NMPC kept (``facts.output_limits``) are drawn as shaded bands
    beyond them on the angle and velocity panels.

    Returns
    -------
    matplotlib.figure.Figure
    """
    first = next(iter(results.values()))
    faults = sorted({t for res in results.values() for t in fault_times(res)})
    labels = first.facts.labels
    rows = _rows(results, panels)
    if not rows:
        raise ValueError(f"nothing to draw for panels {list(panels)}")
    fig = Figure(figsize=(11.5, 1.9 * len(rows) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(rows), 1, sharex=True))
    colors = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (kind, i) in zip(axes, rows):
        for j, (name, res) in enumerate(results.items()):
            single = len(results) == 1
            if single and kind != "gain":  # one run: the title names it
                name = "closed loop"
            _draw(ax, kind, i, name, res, colors[j % len(colors)], labels, single=single)
        if kind == "angle":
            ax.step(
                first.time,
                np.rad2deg(first.references[:, i]),
                where="post",
                color="k",
                lw=0.8,
                ls="--",
                label="reference",
            )
        if kind in ("angle", "velocity"):
            _limit_bands(ax, kind, i, first.facts.output_limits)
        for tf in faults:
            ax.axvline(tf, color="tab:red", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    if len(results) <= 3:  # beside the first panel, off the curves
        axes[0].legend(**OUTSIDE, fontsize=8)
    else:  # many runs: one legend below the panels, off the curves
        handles, names = axes[0].get_legend_handles_labels()
        fig.legend(handles, names, loc="lower center", fontsize=8, ncol=4, frameon=False)
    for ax, (kind, _) in zip(axes[1:], rows[1:]):
        if kind == "gain":  # each gain panel names its own true gain
            ax.legend(**OUTSIDE, fontsize=8)
    for tf in faults:
        _label_fault(axes[0], tf)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06 if len(results) > 3 else 0, 1, 1))
    if path is not None:
        save_figure(fig, path)
    return fig


def _limit_bands(ax, kind: str, i: int, limits: dict | None) -> None:
    """Shade what lies beyond output i's limits (deg or deg/s), keeping the curves' range
    widened just enough to show the limit lines."""
    if not limits:
        return
    if kind == "angle":
        lower, upper = limits["lower_deg"][i], limits["upper_deg"][i]
    else:
        speed = limits["speed_deg_s"][i]
        lower, upper = (None, None) if speed is None else (-speed, speed)
    if lower is None and upper is None:
        return
    bottom, top = ax.get_ylim()
    margin = 0.08 * (top - bottom)
    if upper is not None:
        top = max(top, upper + margin)
    if lower is not None:
        bottom = min(bottom, lower - margin)
    style = {"color": "tab:red", "alpha": 0.12, "lw": 0}
    for start, stop in ((upper, top), (bottom, lower)):
        if start is not None and stop is not None:
            ax.axhspan(start, stop, **style)
            ax.axhline(start if stop == top else stop, color="tab:red", lw=0.7, alpha=0.6)
    ax.set_ylim(bottom, top)


def _draw(ax, kind: str, i: int, name: str, res, color: str, labels: dict, single: bool) -> None:
    """One result's curve on one panel."""
    t = res.time
    if kind == "angle":
        ax.plot(t, np.rad2deg(res.outputs[:, i]), color=color, lw=1.2, label=name)
        ax.set_ylabel(f"{labels['outputs'][i]} (deg)")
    elif kind == "velocity":
        index = res.states.shape[1] // 2 + res.facts.output_index[i]
        ax.plot(t, np.rad2deg(res.states[:, index]), color=color, lw=1.2, label=name)
        ax.set_ylabel(f"d{labels['outputs'][i]} (deg/s)")
    elif kind == "input":
        ax.step(t[:-1], res.inputs[:, i], where="post", color=color, lw=0.9, label=name)
        ax.set_ylabel(f"{labels['inputs'][i]} (N m)")
    elif kind == "step_time":
        ax.plot(t[:-1], 1e3 * res.stats["step_time"], color=color, lw=0.6, label=name)
        ax.set_ylabel("step time (ms)")
        plain_log_axis(ax.yaxis)
    elif kind == "gain":
        gain_label = f"{labels['inputs'][i]} gain"
        ax.set_ylabel(gain_label)
        gains = res.identified_gains()
        if i not in gains:
            return
        ax.plot(t[:-1], gains[i], color=color, lw=1.2, label=f"{name} identified")
        ax.step(
            t[:-1],
            res.actuator_gains[:, i],
            where="post",
            color="k" if single else color,
            lw=0.8,
            ls=":",
            label=f"true {gain_label}" if single else f"{name} true",
        )


def plot_tool(result, path: str | Path | None = None, title: str | None = None) -> Figure:
    """The end-effector path and its position error of a run with tool signals.

    Left: the reference and the actual path of the frame, mm, projected on the plane of
    the two world axes along which they extend most (equal scales). Right: the
    Euclidean position error, mm, against time, with the faults' onsets, the
    ``metrics.tool_band_mm`` band and the time the error is back in it after the first
    onset (:func:`toolbox.ftc.tool_metrics`). Saved to ``path`` if given.

    Raises
    ------
    ValueError
        If the result has no tool signals (its reference is not ``cartesian``).
    """
    if result.tool_references is None or result.tool_positions is None:
        raise ValueError("the result has no tool signals (a run with a cartesian reference)")
    reference = 1e3 * np.asarray(result.tool_references, float)
    actual = 1e3 * np.asarray(result.tool_positions, float)
    both = np.vstack([reference, actual])
    a, b = sorted(np.argsort(np.ptp(both, axis=0))[-2:])
    names = "xyz"
    fig = Figure(figsize=(11.5, 4.4))
    path_ax, error_ax = fig.subplots(1, 2, gridspec_kw={"width_ratios": (1, 1.6)})
    path_ax.plot(reference[:, a], reference[:, b], "k--", lw=0.9, label="reference")
    path_ax.plot(actual[:, a], actual[:, b], color="tab:blue", lw=1.2, label="actual")
    path_ax.plot(*actual[0, [a, b]], "o", color="tab:blue", ms=4, label="start")
    onsets = fault_times(result)
    if onsets:
        k = int(np.searchsorted(result.time, onsets[0] - 1e-9))
        path_ax.plot(*actual[k, [a, b]], "x", color="tab:red", ms=7, mew=1.5, label="fault")
    path_ax.set_aspect("equal", adjustable="datalim")
    path_ax.set_xlabel(f"{names[a]} (mm)")
    path_ax.set_ylabel(f"{names[b]} (mm)")
    path_ax.legend(fontsize=8, loc="best")
    path_ax.grid(alpha=0.3)
    error = np.linalg.norm(reference - actual, axis=1)
    error_ax.plot(result.time, error, color="tab:blue", lw=1.2, label="position error")
    band = result.facts.tool_band_mm
    error_ax.axhline(band, color="tab:green", lw=0.8, ls="--", label=f"band {band:g} mm")
    for tf in onsets:
        error_ax.axvline(tf, color="tab:red", lw=0.8, ls=":")
        _label_fault(error_ax, tf)
    if onsets:
        recovery = tool_metrics(
            result.time, result.tool_references, result.tool_positions, onsets[0], band
        )["recovery_s"]
        if recovery is not None:
            error_ax.axvline(
                onsets[0] + recovery, color="tab:green", lw=0.8, ls=":", label="back in the band"
            )
    error_ax.set_ylim(bottom=0.0)
    error_ax.set_xlabel("time (s)")
    error_ax.set_ylabel("tool position error (mm)")
    error_ax.legend(fontsize=8, loc="upper right")
    error_ax.grid(alpha=0.3)
    reference_settings = result.facts.reference
    if isinstance(reference_settings, CartesianReference):
        path_ax.set_title(f"path of {reference_settings.frame}", fontsize=10)
    fig.suptitle(title or result.facts.name)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig
