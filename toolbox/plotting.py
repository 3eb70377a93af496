"""Figures of closed-loop results (matplotlib, no display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def fault_times(result) -> list[float]:
    """Start times (s) of the faults a result ran with."""
    faults = result.meta.get("config", {}).get("faults", [])
    return sorted({float(f["start_time"]) for f in faults})


def plot_result(result, path: str | Path | None = None, title: str | None = None):
    """Three panels: angles and references (deg), torques (N m), step time (ms)."""
    return plot_overlay({title or result.meta.get("name", "run"): result}, path=path, title=title)


def plot_overlay(
    results: dict,
    path: str | Path | None = None,
    title: str | None = None,
    panels: Sequence[str] = ("angles", "inputs", "step_time"),
):
    """Overlay several results (label -> Result) on shared panels; save if ``path``."""
    first = next(iter(results.values()))
    faults = sorted({t for res in results.values() for t in fault_times(res)})
    labels = first.meta["labels"]
    n_y = len(labels["outputs"])
    rows = []
    if "angles" in panels:
        rows += [("angle", i) for i in range(n_y)]
    if "inputs" in panels:
        rows += [("input", i) for i in range(first.inputs.shape[1])]
    if "step_time" in panels:
        rows.append(("step_time", 0))
    if "gain" in panels:
        rows.append(("gain", 0))
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 1.9 * len(rows) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (kind, i) in zip(axes, rows):
        for j, (name, res) in enumerate(results.items()):
            color = colors[j % len(colors)]
            t = res.time
            if kind == "angle":
                ax.plot(t, np.rad2deg(res.outputs[:, i]), color=color, lw=1.2, label=name)
                ax.set_ylabel(f"{labels['outputs'][i]} (deg)")
            elif kind == "input":
                ax.step(t[:-1], res.inputs[:, i], where="post", color=color, lw=0.9, label=name)
                ax.set_ylabel(f"{labels['inputs'][i]} (N m)")
            elif kind == "step_time":
                ax.plot(t[:-1], 1e3 * res.stats["step_time"], color=color, lw=0.6, label=name)
                ax.set_ylabel("step time (ms)")
                ax.set_yscale("log")
            elif kind == "gain" and "gain_hat" in res.stats:
                gains = np.atleast_2d(res.stats["gain_hat"].T).T
                for a in range(gains.shape[1]):
                    ax.plot(t[:-1], gains[:, a], color=color, lw=1.2, label=f"{name} identified")
                ax.step(
                    t[:-1],
                    res.actuator_gains[:, 0],
                    where="post",
                    color="k",
                    lw=0.8,
                    ls=":",
                    label="true tau1 gain",
                )
                ax.set_ylabel("tau1 gain")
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
        for tf in faults:
            ax.axvline(tf, color="tab:red", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    if len(results) <= 3:
        axes[0].legend(loc="upper right", fontsize=8, ncol=len(results) + 1)
    else:  # many runs: one legend below the panels, off the curves
        handles, names = axes[0].get_legend_handles_labels()
        fig.legend(handles, names, loc="lower center", fontsize=8, ncol=4, frameon=False)
    for tf in faults:
        axes[0].annotate(
            "fault",
            (tf, 1.0),
            xycoords=("data", "axes fraction"),
            color="tab:red",
            fontsize=8,
            ha="left",
            va="bottom",
        )
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06 if len(results) > 3 else 0, 1, 1))
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
