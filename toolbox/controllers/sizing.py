"""Per-signal settings sized from the plant: defaults filled, lengths checked (ConfigError)."""

from __future__ import annotations

import numpy as np

from toolbox.config_loader import ConfigError


def per_signal(key: str, values, n: int, default) -> tuple[float, ...]:
    """``values`` as a tuple of n floats; ``default`` (a float or n floats) when None.

    Raises ConfigError(key) if the length is not n.
    """
    if values is None:
        return tuple(float(v) for v in np.broadcast_to(np.asarray(default, float), (n,)))
    if len(values) != n:
        raise ConfigError(key, f"expected {n} values, got {list(values)}")
    return tuple(float(v) for v in values)


def input_bounds(input_limits, n_u: int) -> tuple[np.ndarray, np.ndarray]:
    """The plant's actuator limits ``(lo (n_u,), hi (n_u,))``, or -inf/+inf when None."""
    if input_limits is None:
        return np.full(n_u, -np.inf), np.full(n_u, np.inf)
    try:
        lo, hi = (np.asarray(b, float) for b in input_limits)
    except (TypeError, ValueError):
        raise ValueError(
            f"input_limits must be a pair (lo, hi) of arrays ({n_u},), got {input_limits!r}"
        ) from None
    if lo.shape != (n_u,) or hi.shape != (n_u,) or np.any(lo >= hi):
        raise ValueError(
            f"input_limits must be a pair (lo, hi) of arrays ({n_u},) with lo < hi, "
            f"got {lo.tolist()} and {hi.tolist()}"
        )
    return lo, hi
