"""Joint-lock diagnoser: a joint at rest that the model says should move.

On an arm with state ``[q, dq]`` (one actuator per joint), each sample the
prediction model replays the last sample from the previous estimate under the
torque the plant held, with the joints found locked so far held (its ``free``
parameters, when it has them):

    e_k = dq(k) - dq_model(k; x(k - 1), u(k - 1)),

the velocity residual per joint, rad/s. A joint that locks decelerates and then
stays at rest whatever the torque: its residual is large while its speed is
about 0. The lock's reaction is a torque on its own joint only, but through the
arm's inertia coupling it changes every joint's speed; the torque that explains
the residual, ``tau_d = M(q) e_k / dt`` (N m, with the arm's mass matrix when the
plant has a rigid-body model), has it on the locked joint alone, so the candidate
each sample is the joint with the largest ``|tau_d|``. It is found locked when, for
``n_samples`` samples in a row, it stays the candidate, its speed is at most
``rest_speed`` and its residual at least ``residual``. A joint that merely
reverses (speed 0 for a sample, as the model predicts) has a small residual; a
torque loss leaves the joint moving. A joint that locks at rest under a torque
that holds it shows nothing until it is asked to move.

The lock is kept to the end of the run: the diagnosis' ``locked`` mask, which a
lock-aware controller plans with (:class:`~toolbox.controllers.adaptive.Adaptive`
with a prediction model with a lock mask), and one event per joint,
``{"type": "joint_lock", "joint": i, "time": s}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.diagnosers.base import Diagnoser, Diagnosis


@dataclass(frozen=True)
class LockSettings:
    """``diagnoser: {type: lock, ...}``.

    Attributes
    ----------
    rest_speed : float
        rad/s: a joint no faster than this is at rest (above the readings' noise).
    residual : float
        rad/s: the smallest velocity residual over one sample that counts as the
        model's motion being refused (above the model's error over one sample).
    n_samples : int
        Consecutive samples both must hold before the joint is found locked.
    """

    rest_speed: float = 0.005
    residual: float = 0.005
    n_samples: int = 3

    def __post_init__(self):
        require(self.rest_speed > 0, "rest_speed", f"must be > 0 rad/s, got {self.rest_speed}")
        require(self.residual > 0, "residual", f"must be > 0 rad/s, got {self.residual}")
        require(self.n_samples >= 1, "n_samples", f"must be >= 1, got {self.n_samples}")

    def build(self, ctx) -> LockDiagnoser:
        """Diagnoser ``lock`` on the prediction model of ``ctx.inner``, with the mass
        matrix of ``ctx.plant``'s rigid-body model where it has one."""
        if ctx.inner is None or ctx.inner.predictor is None:
            raise ConfigError("type", "the lock diagnoser needs the controller's prediction model")
        terms = None if ctx.plant is None else ctx.plant.rigid_body_terms()
        return LockDiagnoser(ctx.inner, self, mass=None if terms is None else terms[0])


class LockDiagnoser(Diagnoser):
    """Finds locked joints from the velocity residual of the controller's prediction model.

    Parameters
    ----------
    controller : Controller
        Gives ``predictor`` (state ``[q, dq, ...]``, one actuator per joint) and
        ``output_index`` (the joint angles) and ``dt``.
    settings : LockSettings, optional
    mass : ca.Function, optional
        ``mass(q) -> M`` (n, n), kg m^2, the arm's mass matrix, which isolates the
        locked joint among those the lock's reaction moves; without it the candidate
        is the joint with the largest velocity residual.

    Attributes
    ----------
    locked : ndarray (n_u,) of bool
        The joints found locked so far.
    """

    finds_locks = True

    def __init__(self, controller, settings: LockSettings | None = None, mass=None):
        f = controller.predictor
        self.settings = LockSettings() if settings is None else settings
        self.n_u = f.n_u
        self.n_y = len(controller.output_index)
        if f.n_x < 2 * f.n_u:
            raise ConfigError(
                "type",
                f"the lock diagnoser needs an arm's state [q, dq] with one actuator per joint; "
                f"the model has {f.n_x} states and {f.n_u} actuators",
            )
        self.predictor = f
        self._free = f.parameters.get("free")
        self._dt = f.dt if controller.dt is None else controller.dt
        self._velocities = slice(f.n_u, 2 * f.n_u)
        self._mass = mass
        self.reset(None)

    def reset(self, x0) -> None:
        self.locked = np.zeros(self.n_u, bool)
        self._streak = (-1, 0)  # (candidate joint, samples in a row it refused to move)
        self._previous = None
        self._residual = np.full(self.n_u, np.nan)
        self._torque = np.full(self.n_u, np.nan)
        self._events: list[dict] = []

    def _params(self) -> np.ndarray:
        params = self.predictor.default_params()
        if self._free is not None:
            params[self._free][self.locked] = 0.0
        return params

    def update(self, t, y, x_hat, u_applied) -> Diagnosis:
        x = np.asarray(x_hat, float)
        if self._previous is not None and u_applied is not None:
            predicted = self.predictor.step(self._previous, u_applied, self._params())
            speed = x[self._velocities]
            self._residual = speed - predicted[self._velocities]
            self._torque = self._residual
            if self._mass is not None:  # the torque that explains it: on the locked joint
                mass = np.asarray(self._mass(self._previous[: self.n_u]))
                self._torque = mass @ self._residual / self._dt
            candidate = int(np.argmax(np.where(self.locked, -np.inf, np.abs(self._torque))))
            refused = (
                abs(speed[candidate]) <= self.settings.rest_speed
                and abs(self._residual[candidate]) >= self.settings.residual
            )
            joint, count = self._streak
            count = (count + 1 if joint == candidate else 1) if refused else 0
            self._streak = (candidate, count)
            if count >= self.settings.n_samples:
                self.locked[candidate] = True
                self._streak = (-1, 0)
                self._events.append({"type": "joint_lock", "joint": candidate, "time": round(t, 9)})
        self._previous = x.copy()
        out = Diagnosis.healthy(self.n_u, self.n_y)
        out.residual = np.abs(self._residual)
        out.alarm = self.locked.copy()
        out.locked = self.locked.copy()
        return out

    def events(self) -> list[dict]:
        return list(self._events)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """``lock_residual`` (n_u,): the velocity residual of this sample, rad/s, and
        ``lock_torque`` (n_u,): the torque that explains it, N m (rad/s without a mass
        matrix)."""
        return {"lock_residual": self._residual.copy(), "lock_torque": self._torque.copy()}
