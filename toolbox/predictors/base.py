"""Abstract predictor: a discrete-time model ``x_next = f(x, u, p)``."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError


class Predictor(ABC):
    """Discrete-time prediction model with run-time parameters.

    ``p`` is a vector of named parts (:attr:`parameters`): ``gain``, one input gain
    per actuator (the model sees the torque ``gain * u``); in a model with input biases,
    ``bias``, one additive torque per actuator, N m (the torque ``gain * u + bias``);
    in a model that can lock joints, ``free``, one 0/1 entry per joint (0: locked).
    The healthy values (:meth:`default_params`) are gains 1, biases 0, every joint
    free. Fault-tolerant decorators change ``p``; the predictor itself never changes.

    Subclasses implement :meth:`expression`; the base class builds, once,

    * :attr:`function`: CasADi ``Function`` ``(x[n_x], u[n_u], p[n_p]) -> x_next[n_x]``
      for building optimization problems (SX, exact derivatives);
    * :meth:`step`: a fast numeric one-step call.

    Attributes
    ----------
    dt : float
        Sampling period in s.
    state_labels, input_labels : tuple of str
        Signal names, as the plant's.
    """

    state_labels: tuple[str, ...] = ()
    input_labels: tuple[str, ...] = ()
    #: Indices of constant input-disturbance states in the model's state (an offset-free
    #: model's, :class:`~toolbox.controllers.offset_free.InputDisturbanceModel`); none here.
    disturbance_index: tuple[int, ...] = ()

    def __init__(self, dt: float):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.dt = float(dt)
        x = ca.SX.sym("x", self.n_x)
        u = ca.SX.sym("u", self.n_u)
        p = ca.SX.sym("p", self.n_p)
        self.function = ca.Function(
            "predictor", [x, u, p], [self.expression(x, u, p)], ["x", "u", "p"], ["x_next"]
        )
        packed = ca.SX.sym("xup", self.n_x + self.n_u + self.n_p)
        splits = [0, self.n_x, self.n_x + self.n_u, packed.numel()]
        self._packed = ca.Function(
            "predictor_packed", [packed], [self.function(*ca.vertsplit(packed, splits))]
        )

    @property
    def n_x(self) -> int:
        return len(self.state_labels)

    @property
    def n_u(self) -> int:
        return len(self.input_labels)

    @property
    def parameters(self) -> dict[str, slice]:
        """The named parts of ``p``: ``gain`` (n_u,) here; ``bias`` (n_u,) in a model with
        input biases, ``free`` (n_q,) in a model with a lock mask; each name maps to its
        slice of ``p``."""
        return {"gain": slice(0, self.n_u)}

    @property
    def n_p(self) -> int:
        """Number of model parameters (the length of :attr:`parameters`)."""
        return max(part.stop for part in self.parameters.values())

    def default_params(self) -> np.ndarray:
        """Healthy parameters, shape (n_p,): every gain 1, every bias 0, every joint free."""
        params = np.ones(self.n_p)
        if "bias" in self.parameters:
            params[self.parameters["bias"]] = 0.0
        return params

    def part(self, name: str, key: str = "predictor") -> slice:
        """The slice of ``p`` named ``name``; ConfigError at ``key`` when the model has none."""
        parts = self.parameters
        if name not in parts:
            raise ConfigError(
                key,
                f"the prediction model {self!r} has no {name!r} parameters "
                f"(it has {', '.join(parts)})",
            )
        return parts[name]

    @abstractmethod
    def expression(self, x, u, p):
        """Next state as a CasADi SX expression of x (n_x,), u (n_u,) and p (n_p,)."""

    def step(self, x, u, p=None) -> np.ndarray:
        """Numeric next state, shape (n_x,), for x (n_x,), u (n_u,), p (n_p,) (default ones)."""
        p = self.default_params() if p is None else p
        packed = np.concatenate([np.asarray(x, float), np.asarray(u, float), np.asarray(p, float)])
        if packed.shape != (self.n_x + self.n_u + self.n_p,):
            raise ValueError(
                f"expected x ({self.n_x},), u ({self.n_u},), p ({self.n_p},); "
                f"got {np.shape(x)}, {np.shape(u)}, {np.shape(p)}"
            )
        if self._step_buffer is None:  # one buffered call, no argument conversion (3-5x faster)
            self._step_in = np.zeros(packed.size)
            self._step_out = np.zeros(self.n_x)
            buffer, evaluate = self._packed.buffer()
            buffer.set_arg(0, memoryview(self._step_in))
            buffer.set_res(0, memoryview(self._step_out))
            self._step_buffer = (buffer, evaluate)
        self._step_in[:] = packed
        self._step_buffer[1]()
        return self._step_out.copy()

    _step_buffer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        for key in ("_step_buffer", "_step_in", "_step_out"):  # rebuilt on first use
            state.pop(key, None)
        return state

    def simulate(self, x0, inputs, p=None) -> np.ndarray:
        """Free-run from x0 (n_x,) under inputs (T, n_u); return states (T + 1, n_x)."""
        states = [np.asarray(x0, float)]
        for u in np.asarray(inputs, float):
            states.append(self.step(states[-1], u, p))
        return np.array(states)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt})"
