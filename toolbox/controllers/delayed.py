"""A one-sample input delay between a controller and the plant, as on hardware.

The solve of sample k runs while the plant holds the input of sample k - 1:
``InputDelay(inner)`` returns from :meth:`commit` the input the inner
controller committed one sample earlier (zeros at the first sample) and keeps
the new one for the next sample. A controller built for it
(``NMPC(input_delay=1)``) plans for it; any other is not told.
"""

from __future__ import annotations

import numpy as np

from toolbox.controllers.base import ControllerWrapper, Solution


class InputDelay(ControllerWrapper):
    """Applies each input of ``inner`` one sample late.

    Diagnostics add ``computed_input`` (n_u,): the input computed this sample,
    which the plant gets at the next one.
    """

    def __init__(self, inner):
        super().__init__(inner)
        self._held = None
        self._computed = None

    def reset(self, x0, u0=None) -> None:
        self.inner.reset(x0, u0)
        self._held, self._computed = None, None

    def commit(self, solution: Solution) -> np.ndarray:
        computed = np.asarray(self.inner.commit(solution), float).copy()
        applied = np.zeros_like(computed) if self._held is None else self._held
        self._held, self._computed = computed, computed
        return applied

    def diagnostics(self) -> dict:
        return {**self.inner.diagnostics(), "computed_input": self._computed}

    def __repr__(self) -> str:
        return f"InputDelay<{self.inner!r}>"
