"""Abstract plant interface: a continuous-time system sampled with a zero-order hold."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from functools import cached_property

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError
from toolbox.models.faults import actuator_faults, actuator_gains, checked_faults, deliver
from toolbox.models.joint_lock import JointLocks, LockFault, constrained_rhs


class Plant(ABC):
    """A plant simulated between samples with its inputs held constant.

    Subclasses define the labels and :meth:`rhs_symbolic`; the base class
    builds the sampled step once (RK4 sub-steps in CasADi) and applies the
    actuator faults, which controllers never see: each sample it computes the
    torque that reaches the joints numerically (:func:`toolbox.models.faults.deliver`,
    remembering what a stuck actuator holds) and passes it to the step.

    Joint locks (:class:`~toolbox.models.joint_lock.LockFault`) change the dynamics
    instead: from the sample a lock begins the plant steps with
    :attr:`lock_step_function`, the locked joint braking at a constant rate and then
    held exactly at rest, the others moving under the constraint.

    Parameters
    ----------
    dt : float
        Sampling period in s.
    faults : sequence of faults
        Registered faults (:mod:`toolbox.models.faults`); the plant applies the
        actuator faults among them, in order, and the joint locks. Every fault is
        checked: one that does not fit raises ConfigError with key ``faults[i]...``.
    n_substeps : int
        RK4 sub-steps per sample.
    """

    state_labels: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    input_labels: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    output_labels: tuple[str, ...] = ()
    output_index: tuple[int, ...] = ()
    """Indices of the measured outputs in the state vector."""

    def __init__(self, dt: float, faults: Sequence = (), n_substeps: int = 10):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        if int(n_substeps) < 1:
            raise ValueError(f"n_substeps must be >= 1, got {n_substeps!r}")
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.faults = checked_faults(faults, self)
        self._actuator_faults = actuator_faults(self.faults)
        x = ca.SX.sym("x", self.n_x)
        u = ca.SX.sym("u", self.n_u)
        g = ca.SX.sym("g", self.n_u)
        # g multiplies the torque inside the functions (a batch simulation's gains);
        # step() passes the delivered torque with g = 1
        self.rhs_function = ca.Function(
            "rhs", [x, u, g], [self.rhs_symbolic(x, g * u)], ["x", "u", "g"], ["dx"]
        )
        # the sub-steps call rhs_function on SX (inlined, the same expression graph
        # as calling rhs_symbolic each time, built about 9x faster)
        healthy = ca.DM.ones(self.n_u)
        self.step_function = ca.Function(
            "plant_step",
            [x, u, g],
            [
                rk4(
                    lambda xs, us: self.rhs_function(xs, us, healthy),
                    x,
                    g * u,
                    self.dt,
                    self.n_substeps,
                )
            ],
            ["x", "u", "g"],
            ["x_next"],
        )
        locks = [f for f in self.faults if isinstance(f, LockFault)]
        self._locks = JointLocks(locks, self.n_u, self.dt) if locks else None
        self.t = 0.0
        self.x = np.zeros(self.n_x)
        self._held = np.zeros(len(self._actuator_faults))

    @property
    def n_x(self) -> int:
        return len(self.state_labels)

    @property
    def n_u(self) -> int:
        return len(self.input_labels)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the actuators, each shape (n_u,) in input units.

        Unbounded (-inf, +inf) unless the plant declares limits.
        """
        return np.full(self.n_u, -np.inf), np.full(self.n_u, np.inf)

    #: Joint position limits ``(lower (n_y,), upper (n_y,))`` of the outputs in rad, or None
    #: when the plant declares none (the NMPC's ``joint_limits: urdf`` reads them).
    position_limits: tuple[np.ndarray, np.ndarray] | None = None
    #: Joint speed limits (n_y,) in rad/s, or None (``velocity_limits: urdf``).
    velocity_limits: np.ndarray | None = None

    @property
    def state_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the state, each shape (n_x,) in state units.

        Unbounded unless the plant declares limits (a URDF arm's joint range). A config's
        initial state must lie inside them.
        """
        return np.full(self.n_x, -np.inf), np.full(self.n_x, np.inf)

    @abstractmethod
    def rhs_symbolic(self, x, u):
        """Continuous-time derivative dx/dt as a CasADi expression of x (n_x,) and u (n_u,).

        ``u`` is the torque that reaches the joints (after any actuator gain).
        """

    def rigid_body_terms(self) -> tuple[ca.Function, ca.Function] | None:
        """The rigid-body model ``M(q) ddq + n(q, dq) = u`` of an arm with state [q, dq].

        Returns
        -------
        (mass, bias) or None
            CasADi functions ``mass(q) -> M`` (n_q, n_q), kg m^2, and
            ``bias(x) -> n`` (n_q,), N m: Coriolis, centrifugal, gravity and
            friction torques, with n_q = n_u joints; None for a plant that is
            not such an arm (the default).
        """
        return None

    @cached_property
    def lock_step_function(self) -> ca.Function | None:
        """One sample with locked joints, ``(x, u, free, accel) -> x_next``; None if none can lock.

        RK4 with the plant's sub-steps of
        :func:`~toolbox.models.joint_lock.constrained_rhs` on :meth:`rigid_body_terms`,
        the torque ``u`` (n_u,) N m, the mask ``free`` (n_u,; 1 moves, 0 locked) and the
        locked joints' accelerations ``accel`` (n_u,) rad/s^2 held over the sample (RK4
        integrates a constant acceleration exactly). Built once, on first use (the
        check of a lock fault, at construction); None for a plant without a rigid-body
        model, which then cannot take a ``lock`` fault. A plant that locks joints its
        own way overrides it with a function of the same inputs.
        """
        terms = self.rigid_body_terms()
        if terms is None:
            return None
        mass, bias = terms
        n = self.n_u
        x, u = ca.SX.sym("x", self.n_x), ca.SX.sym("u", n)
        free, accel = ca.SX.sym("free", n), ca.SX.sym("accel", n)
        x_next = rk4(
            lambda xs, us: constrained_rhs(mass, bias, xs, us, free, accel),
            x,
            u,
            self.dt,
            self.n_substeps,
        )
        return ca.Function(
            "plant_lock_step",
            [x, u, free, accel],
            [x_next],
            ["x", "u", "free", "accel"],
            ["x_next"],
        )

    def locked_joints(self) -> np.ndarray:
        """Bool mask (n_u,) of the joints locked now: braking or held at rest."""
        if self._locks is None:
            return np.zeros(self.n_u, dtype=bool)
        return self._locks.locked.copy()

    #: Names of the frames :meth:`frame_position` knows (links of an arm); none by default.
    frames: tuple[str, ...] = ()

    def frame_position(self, frame: str) -> ca.Function:
        """Forward kinematics of a frame: ``frame_position(q) -> p``.

        Parameters
        ----------
        frame : str
            One of :attr:`frames`.

        Returns
        -------
        casadi.Function
            Named ``frame_position``, SX (it inlines into an NMPC's expressions): input
            ``q`` (n_q,), the joint angles (the outputs, rad); output ``p`` (3,), the
            frame's origin in the world frame of the plant's dynamics, m.

        Raises
        ------
        ConfigError
            At key ``frame``: the plant has no frames, or does not know this one (the
            message lists those it knows).
        """
        q = ca.SX.sym("q", len(self.output_index))
        position, _ = self._checked_pose(frame, q)
        return ca.Function("frame_position", [q], [position], ["q"], ["p"])

    def frame_pose(self, frame: str) -> ca.Function:
        """Position and orientation of a frame: ``frame_pose(q) -> (p, R)``.

        As :meth:`frame_position`, with the second output ``R`` (3, 3): the frame's axes
        in the world frame, as columns.
        """
        q = ca.SX.sym("q", len(self.output_index))
        position, rotation = self._checked_pose(frame, q)
        return ca.Function("frame_pose", [q], [position, rotation], ["q"], ["p", "R"])

    def _checked_pose(self, frame: str, q):
        if not self.frames:
            raise ConfigError("frame", f"the plant {type(self).__name__} has no frames")
        if frame not in self.frames:
            raise ConfigError(
                "frame",
                f"unknown frame {frame!r}; the plant's frames: {', '.join(self.frames)}",
            )
        return self._frame_pose(frame, q)

    def _frame_pose(self, frame: str, q: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Position (3,), m, and orientation (3, 3) of a known frame as expressions of the
        joint angles q (rad); plants that declare :attr:`frames` define it."""
        raise NotImplementedError(f"{type(self).__name__} declares frames but no kinematics")

    def rhs(self, x, u) -> np.ndarray:
        """Numeric dx/dt, shape (n_x,), for healthy actuators."""
        x, u = self._check(x, u)
        return np.asarray(self.rhs_function(x, u, np.ones(self.n_u))).ravel()

    def actuator_gains(self, t: float | None = None) -> np.ndarray:
        """True effectiveness of each actuator at time t (default: now), shape (n_u,).

        The product of the faults' factors on the command: a loss's gain, a
        drift's ramp, 0 for a stuck or floating actuator, 1 under a bias.
        """
        return actuator_gains(self.faults, self.t if t is None else t, self.n_u)

    def delivered_torque(self, u) -> np.ndarray:
        """Torque the faulty actuators would deliver for command u now, shape (n_u,), N m."""
        _, u = self._check(self.x, u)
        return deliver(self._actuator_faults, self.t, u, self._held)[0]

    def held_torques(self) -> np.ndarray:
        """What each actuator fault let through during the last sample, (n_faults,), N m.

        A stuck actuator holds this value; zeros after :meth:`reset`.
        """
        return self._held.copy()

    def reset(self, x0=None) -> np.ndarray:
        """Set t = 0, the state to x0 (default zeros), forget held torques, free every
        joint; return the state."""
        self.t = 0.0
        self.x = np.zeros(self.n_x) if x0 is None else self._check(x0, np.zeros(self.n_u))[0]
        self._held = np.zeros(len(self._actuator_faults))
        if self._locks is not None:
            self._locks.reset()
        return self.x.copy()

    def step(self, u) -> np.ndarray:
        """Hold u for one sample (faults evaluated at the sample start); return the new state."""
        x, u = self._check(self.x, u)
        delivered, self._held = deliver(self._actuator_faults, self.t, u, self._held)
        if self._locks is not None and self._locks.begin(self.t, x):
            locks = self._locks
            x_next = self.lock_step_function(x, delivered, locks.free, locks.accel)
            self.x = locks.end(np.asarray(x_next).ravel())
        else:
            self.x = np.asarray(self.step_function(x, delivered, np.ones(self.n_u))).ravel()
        self.t += self.dt
        return self.x.copy()

    def to_iosys(self, name: str | None = None):
        """The plant as a continuous-time ``control.NonlinearIOSystem``, faults included.

        States, inputs and outputs carry the plant's labels; the input is the
        commanded torque (N m) and the update function ``updfcn(t, x, u,
        params)`` is :meth:`rhs` of the torque the faults deliver at time t
        (:func:`~toolbox.models.faults.deliver`). Two differences from the
        sampled plant: a drift ramps continuously (the plant holds each
        sample's value), and, without memory, a stuck actuator holds
        ``params["held"][i]`` N m (fault i; default :meth:`held_torques` at
        the time of the call, so build it after the onset, or pass the
        torque). A plant with a joint lock has no such system: ValueError.

        Parameters
        ----------
        name : str, optional
            System name (default: the plant's class name).
        """
        import control

        if self._locks is not None:
            raise ValueError(
                "to_iosys: a plant with a lock fault has no continuous-time system "
                "(the lock keeps the brake's state); simulate it with step()"
            )
        faults = self._actuator_faults

        def updfcn(t, x, u, params):
            delivered, _ = deliver(faults, t, np.asarray(u, float), params["held"])
            return self.rhs(np.asarray(x, float), delivered)

        def outfcn(t, x, u, params):
            return np.asarray(x, float)[list(self.output_index)]

        return control.nlsys(
            updfcn,
            outfcn,
            states=list(self.state_labels),
            inputs=list(self.input_labels),
            outputs=list(self.output_labels),
            params={"held": self.held_torques()},
            name=name or type(self).__name__,
        )

    def output(self, x) -> np.ndarray:
        """Measured outputs of a state, shape (n_y,)."""
        return np.asarray(x)[list(self.output_index)]

    def _check(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.shape != (self.n_x,):
            raise ValueError(f"state must have shape ({self.n_x},), got {x.shape}")
        if u.shape != (self.n_u,):
            raise ValueError(f"input must have shape ({self.n_u},), got {u.shape}")
        return x, u

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt})"


def rk4(f, x, u, dt: float, n_substeps: int):
    """Integrate dx/dt = f(x, u) over dt with n_substeps classical RK4 steps (symbolic)."""
    h = dt / n_substeps
    for _ in range(n_substeps):
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
