"""Reference profiles: piecewise-constant steps given in degrees.

A reference (any registered ``references`` entry) is a frozen dataclass with
``n_y``, ``sample(t) -> (T, n_y)`` in rad, ``step_samples(dt)`` (the first
sample of each metric interval) and ``check(plant)``, which raises ConfigError
(key relative to the reference) if it does not fit the plant's outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError, require


@dataclass(frozen=True)
class StepReference:
    """Piecewise-constant reference: ``angles_deg[i]`` from ``times[i]`` on.

    Before the first time the reference is ``initial_deg`` (the rest position).
    The number of outputs is the length of the rows.

    Attributes
    ----------
    times : tuple of float
        Step times in s, increasing, >= 0.
    angles_deg : tuple of tuple of float
        One row of output references (deg) per step.
    initial_deg : tuple of float or None
        Reference before the first step, deg; zeros by default.
    """

    times: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0)
    angles_deg: tuple[tuple[float, ...], ...] = (
        (40.0, -30.0),
        (-20.0, 30.0),
        (30.0, -20.0),
        (-30.0, 40.0),
    )
    initial_deg: tuple[float, ...] | None = None

    def __post_init__(self):
        require(len(self.times) >= 1, "times", "needs at least one step time")
        require(
            len(self.angles_deg) == len(self.times),
            "angles_deg",
            f"needs one row per step time ({len(self.times)}), got {len(self.angles_deg)}",
        )
        n_y = len(self.angles_deg[0]) if self.angles_deg else 0
        require(n_y >= 1, "angles_deg", "rows need at least one angle")
        require(
            all(len(row) == n_y for row in self.angles_deg),
            "angles_deg",
            f"every row needs {n_y} angles (as the first)",
        )
        require(
            self.initial_deg is None or len(self.initial_deg) == n_y,
            "initial_deg",
            f"needs {n_y} angles (as the rows of angles_deg), got {list(self.initial_deg or ())}",
        )
        require(
            all(b > a for a, b in zip(self.times, self.times[1:])) and self.times[0] >= 0,
            "times",
            f"must be >= 0 and strictly increasing, got {list(self.times)}",
        )

    @property
    def n_y(self) -> int:
        """Number of outputs."""
        return len(self.angles_deg[0])

    def check(self, plant) -> None:
        """ConfigError (key ``angles_deg``) unless there is one angle per plant output."""
        n_y = len(plant.output_index)
        if self.n_y != n_y:
            labels = ", ".join(plant.output_labels)
            raise ConfigError(
                "angles_deg",
                f"the plant has {n_y} outputs ({labels}), got {self.n_y} angles per step",
            )

    def sample(self, t) -> np.ndarray:
        """References in rad at times t (T,), shape (T, n_y)."""
        t = np.atleast_1d(np.asarray(t, float))
        initial = np.zeros(self.n_y) if self.initial_deg is None else self.initial_deg
        table = np.deg2rad(np.vstack([initial, self.angles_deg]))
        index = np.searchsorted(np.asarray(self.times) - 1e-9, t, side="right")
        return table[index]

    def step_samples(self, dt: float) -> np.ndarray:
        """Index of the first sample at or after each step time, shape (n_steps,)."""
        return np.ceil(np.asarray(self.times) / dt - 1e-9).astype(int)
