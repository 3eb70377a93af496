"""Draw layers.png: the floors of docs/architecture.md and the imports between them.

Run from anywhere: ``python docs/figures/architecture/draw_layers.py``. The floors
come from the doc's ``text floors`` table, the imports from the source (the
graph of tests/test_architecture.py), so the figure shows the package as it is.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

from matplotlib.figure import Figure

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests"))

from test_architecture import import_graph  # noqa: E402
from test_architecture_docs import floor_of, floors  # noqa: E402

#: Built-in settings classes (setup.cfg's entry points) by the floor of the module holding them.
ROLES = {
    "controllers": "controllers, optimizers,\nwrappers, estimators",
    "predictors": "analytic, fcc",
    "ground": "plants, faults,\nreferences",
}


def draw(path: Path) -> None:
    table = floors()
    n = len(table)
    graph = import_graph()
    edges = Counter((floor_of(m, table), floor_of(t, table)) for m, ts in graph.items() for t in ts)
    fig = Figure(figsize=(10, 6.4))
    ax = fig.add_axes([0.01, 0.01, 0.98, 0.92])
    ax.set_xlim(0, 10)
    ax.set_ylim(-0.6, n)
    ax.axis("off")
    for i, (name, modules) in enumerate(table):
        height = n - 1 - i
        y = height
        ax.add_patch(_box(0.2, y - 0.35, 6.1, 0.7, "#e8eef7" if height % 2 else "#f4f4f4"))
        ax.text(0.35, y + 0.12, name, fontsize=11, weight="bold", va="center")
        ax.text(0.35, y - 0.16, "  ".join(modules), fontsize=8.5, va="center", family="monospace")
        within = edges.get((height, height), 0)
        ax.text(6.25, y + 0.2, f"{within} within", fontsize=7.5, ha="right", color="#555")
        if name in ROLES:
            ax.text(
                8.55, y, f"entries of\n{ROLES[name]}", fontsize=8.5, va="center", color="#2e7d32"
            )
    downward = sorted((p for p in edges if p[0] > p[1]), key=lambda p: (p[0] - p[1], p))
    for j, (src, dst) in enumerate(downward):
        x = 6.5 + j * (1.9 / max(len(downward) - 1, 1))
        ax.annotate(
            "",
            (x, dst + 0.33),
            (x, src - 0.33),
            arrowprops={"arrowstyle": "->", "color": "#3465a4", "lw": 0.8},
        )
        ax.text(x, src - 0.42, str(edges[src, dst]), fontsize=6.5, ha="center", va="top")
    down = sum(c for (s, d), c in edges.items() if s > d)
    up = sum(c for (s, d), c in edges.items() if s < d)
    fig.suptitle(
        f"toolbox: {len(graph)} modules on {n} floors; imports down a floor: {down}, up: {up}",
        fontsize=11,
    )
    registry_note = (
        "registry (ground): role -> name -> settings class (settings.build(ctx)), "
        "filled from entry points ftnmpc.<role> and a config's plugins: [...]"
    )
    ax.text(0.2, -0.5, registry_note, fontsize=8.5, color="#333")
    fig.savefig(path, dpi=110)


def _box(x, y, w, h, color):
    from matplotlib.patches import FancyBboxPatch

    return FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.02", fc=color, ec="#888")


if __name__ == "__main__":
    draw(Path(__file__).with_name("layers.png"))
