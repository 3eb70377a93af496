"""Reference profiles: piecewise-constant steps given in degrees."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import require


@dataclass(frozen=True)
class StepReference:
    """Piecewise-constant reference: ``angles_deg[i]`` from ``times[i]`` on.

    Before the first time the reference is ``initial_deg`` (the rest position).

    Attributes
    ----------
    times : tuple of float
        Step times in s, increasing, >= 0.
    angles_deg : tuple of tuple of float
        One row of output references (deg) per step.
    initial_deg : tuple of float
        Reference before the first step, deg.
    """

    times: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0)
    angles_deg: tuple[tuple[float, ...], ...] = (
        (40.0, -30.0),
        (-20.0, 30.0),
        (30.0, -20.0),
        (-30.0, 40.0),
    )
    initial_deg: tuple[float, ...] = (0.0, 0.0)

    def __post_init__(self):
        require(len(self.times) >= 1, "times", "needs at least one step time")
        require(
            len(self.angles_deg) == len(self.times),
            "angles_deg",
            f"needs one row per step time ({len(self.times)}), got {len(self.angles_deg)}",
        )
        require(
            all(len(row) == len(self.initial_deg) for row in self.angles_deg),
            "angles_deg",
            f"every row needs {len(self.initial_deg)} angles (as initial_deg)",
        )
        require(
            all(b > a for a, b in zip(self.times, self.times[1:])) and self.times[0] >= 0,
            "times",
            f"must be >= 0 and strictly increasing, got {list(self.times)}",
        )

    @property
    def n_y(self) -> int:
        return len(self.initial_deg)

    def sample(self, t) -> np.ndarray:
        """References in rad at times t (T,), shape (T, n_y)."""
        t = np.atleast_1d(np.asarray(t, float))
        table = np.deg2rad(np.vstack([self.initial_deg, self.angles_deg]))
        index = np.searchsorted(np.asarray(self.times) - 1e-9, t, side="right")
        return table[index]

    def step_samples(self, dt: float) -> np.ndarray:
        """Index of the first sample at or after each step time, shape (n_steps,)."""
        return np.ceil(np.asarray(self.times) / dt - 1e-9).astype(int)
