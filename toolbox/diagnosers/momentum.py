"""Generalized-momentum observer on the sampled arm model, with RLS identification and CUSUM.

For an arm ``M(q) ddq + n(q, dq) = g * u + b`` (``g``: effectiveness per
joint, ``b``: additive torque, N m) the generalized momentum ``p = M(q) dq``
obeys ``dp/dt = g * u + b + C(q, dq)^T dq - gravity(q) - friction(dq)``: its
change over a sample is the applied torque plus terms of the model, joint by
joint. The observer is built on the *sampled* plant, exactly: from the estimate
x(k), with the torque u(k) held, the model's momentum after one sample,
``p_model(k + 1; g, b) = p(F(x(k), g * u(k) + b))``, comes from the plant's own
discretization F (RK4 with the plant's sub-steps, unless ``n_substeps`` says
otherwise, on the plant's M(q) and n(q, dq)), so that on the plant's own model a
fault-free sample leaves
nothing unexplained (to machine precision from the true state; a rectangle
rule on ``dp/dt`` would leave errors of the size of a fault in fast moves).
What the model with the current (g_hat, b_hat) misses,

    e_k = p(x(k + 1)) - p_model(k + 1; g_hat, b_hat),   tau_d = S_b^-1 e_k,

with ``S_b = d p_model / d b`` (n, n) from CasADi's automatic differentiation,
is the constant joint torque over the sample that explains the momentum
change, the joints' coupling within the sample included: a loss on joint i,
an additive torque ``(g_i - 1) u_i`` on joint i, gives ``tau_d`` on joint i
only. Per joint:

* the torque lost to the fault, ``w_k = -(tau_d + (g_hat - 1) u + b_hat)``
  (= (1 - g) u - b), and the observer residual ``r`` that follows it with gain
  K (1/s), ``r <- r + K dt (w - r)`` (the discrete form of De Luca's
  ``r = K (p - p0 - integral(u + C^T dq - gravity - friction + r))``; K dt = 1
  is one sample);
* detection (``test: glr``, the default): the unexplained momentum
  ``P_k = sum w dt`` (N m s) gains a slope (1 - g) u - b at the fault's onset.
  For onsets W = 1, 2, 4, ... samples back (to ``max_window`` s), the least
  squares fit of a broken line to P over the last 2 W + 1 samples (flat, then
  a ramp from the onset) estimates the lost torque T_W (N m); the test is
  ``|T_W| / sigma_W > h`` with sigma_W the measured spread of T_W without a
  fault (from the warm-up, then tracked on the samples that look fault-free).
  The spread scales with the posture: w is about M(q) times the change of the
  velocity estimate's error over a sample, so sigma_W,i = c_W,i ||M_i(q)||, with
  ``||M_i(q)||`` the norm of the inertia matrix's row i at the current estimate and
  c_W,i the spread measured in those units (a yaw joint's inertia changes
  fourfold with the pitch joints' posture; a tracked spread in N m would lag it).
  The noise of ``w`` is not white: ``w`` is a difference of noisy momentum
  estimates, so its sums over a window stay bounded (on the 2-DOF arm with
  0.05 deg encoders and the EKF, the sum over 64 samples spreads 0.15 times
  what independent samples would give), and a test on P sees a fault several
  times sooner than one on ``w``. h is the chi^2(1) tail that gives the stated
  false-alarm rate over every window and joint of every sample (Bonferroni,
  an upper bound: the windows overlap);
* or (``test: cusum``) a two-sided CUSUM on ``w / sigma`` (sigma: the noise of
  ``w``, from its first differences) whose threshold h gives the stated
  false-alarm rate by Siegmund's approximation of the in-control run length,
  for independent samples. Either way a residual per joint isolates by joint on
  a fully actuated arm;
* with ``innovation_test``, also the loss signatures in the innovations of the
  loop's EKF (:mod:`toolbox.diagnosers.signature`), which see a loss before the
  state estimate has followed it; the false-alarm rate is split between the tests;
* identification: recursive least squares with forgetting on
  ``tau_d,i + g_hat_i u_i + b_hat_i = g_i u_i (+ b_i)``; refit at the alarm from the
  test's onset (the window's break, or the CUSUM's change point), so that the
  estimate starts from the fault's samples only, and fitted again ``settle`` s later:
  by default (``identification: readings``) to the readings since the onset, an
  output-error fit of the model run from a fitted initial state with the held
  torques, which the state estimate's lag after the fault does not bias; or
  (``momentum``) by the least squares over the samples since the alarm. b is
  estimated only with ``bias``; it is separable from g only where the torque varies
  (``identifiable``).

The controller plans with g of the alarmed joints only; a joint without an
alarm is planned healthy (its least-squares estimate is recorded as ``gain_rls``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.diagnosers.base import Diagnoser, Diagnosis
from toolbox.diagnosers.cusum import chi2_threshold, cusum_threshold
from toolbox.diagnosers.signature import SignatureBank
from toolbox.models.base import rk4
from toolbox.registry import Entry

HOUR = 3600.0

#: Detection tests of the momentum observer (``test``).
TESTS = ("glr", "cusum")

#: What an alarmed joint's effectiveness is refitted from (``identification``).
IDENTIFICATIONS = ("momentum", "readings")

#: Gauss-Newton iterations of a fit to the readings, at most; it stops earlier once
#: the gains move less than :data:`_FIT_TOLERANCE`.
_FIT_ITERATIONS = 6
_FIT_TOLERANCE = 1e-5

#: A window's noise estimate is updated on samples whose statistic is below this many
#: of its standard deviations (a slowly growing fault does not inflate it) ...
_GATE = 3.0
#: ... and is scaled by the variance kept by that truncation of a normal (0.9733).
_GATE_VARIANCE = 0.9733


def broken_line_slope(window: int) -> np.ndarray:
    """Weights (2 window + 1,) of the least-squares ramp of a broken line over samples.

    The line is flat over the first ``window`` + 1 samples and rises from there
    over the last ``window``; ``weights @ p`` is its slope per sample, fitted to
    p (2 window + 1,) with an unknown level.
    """
    j = np.arange(2 * window + 1)
    design = np.stack([np.ones(len(j)), np.maximum(0, j - window)], axis=1)
    return np.linalg.pinv(design)[1]


@dataclass(frozen=True)
class MomentumSettings:
    """``diagnoser: {type: momentum, ...}``.

    Attributes
    ----------
    observer_gain : float
        K, 1/s: bandwidth of the reported residual r (K dt <= 1; 1/dt: no filtering).
    forgetting : float
        Forgetting factor of the least squares per sample, in (0, 1]: memory
        about 1 / (1 - forgetting) samples.
    false_alarm_rate : float
        Target false alarms per hour of fault-free running, over all actuators;
        sets the test's threshold.
    test : {"glr", "cusum"}
        The detection test: the broken-line fit to the unexplained momentum over a
        bank of onsets (``glr``), or the CUSUM on the per-sample lost torque, which
        takes its samples for independent (``cusum``).
    max_window : float
        s (``glr``): the longest onset tried; the windows are 1, 2, 4, ... samples
        up to it. Longer windows find smaller faults, later.
    shift : float
        (``cusum``) Shift of the normalized residual (in noise standard
        deviations) the CUSUM is designed for; its drift is shift / 2.
    warmup : float
        s after the start before any alarm (the noise level is learnt meanwhile).
    noise_window : float
        s: time constant of the noise estimate of each residual (for a ``glr``
        window, at least four times the samples it spans).
    noise_floor : float
        N m: the smallest noise standard deviation assumed (readings without noise
        would otherwise make every rounding error an alarm).
    settle : float
        s after an alarm during which the other joints' tests are held at zero:
        the fault's first samples leak into their residuals through the state
        estimate (which lags the fault) until the model and the estimator use the
        identified gain. A second fault is detected after it.
    identification : {"momentum", "readings"}
        What the fit of an alarmed joint ``settle`` s after its alarm is made from:
        the lost torque of the momentum over the samples since the alarm
        (``momentum``), or the readings themselves (``readings``): the output-error
        least squares of the model's readings (one RK4 step per sample), simulated
        from a fitted initial state with the held torques, to the readings since
        the alarm's onset (at most ``identification_window`` s). The state
        estimate's lag after a fault, which biases the lost torque while the
        estimate catches up, does not enter that fit. Either way the least
        squares on the lost torque go on from the fit.
    identification_window : float
        s (``readings``): the longest stretch of readings one fit uses.
    fit_steps_per_sample : int or None
        (``readings``) Model steps of the fit run per sample: one RK4 step and its
        Jacobian for one sample of the fit's window (a fit replays its window a few
        times, once per Gauss-Newton step and step halving: about 100 steps for a 0.5 s
        window at 15 ms). The fit's result is taken in the sample its last step runs
        in. None: the whole fit in the sample it starts (6 to 8 ms on the 2-DOF and
        3-DOF arms); a bound keeps the cost per sample down on a 6- or 7-joint arm.
    bias : bool
        Identify the additive torque b beside g (a second regressor).
    min_excitation : float
        N m: below this standard deviation of a joint's torque over the
        identification window, g and b are reported not identifiable.
    actuators : tuple of int or None
        Joints diagnosed; None: all.
    inform_estimator : bool
        With an EKF that estimates gains (``controller.estimator.gains``), fuse the
        identified gain of each alarmed joint, and the healthy gain 1 of each other
        diagnosed joint, into the filter's gain states every sample from the first
        alarm on (:meth:`~toolbox.estimators.ekf.EKF.observe_gains`), so that the
        filter stops explaining one joint's loss by moving the other gains.
    healthy_gain_std : float
        The standard deviation with which a joint without an alarm is told gain 1
        (at least its least squares' own): loose enough that the filter's small
        moves of that gain are not corrected every sample, tight enough to stop
        the plunge of a weakly observable gain.
    innovation_test : bool
        Also test the loop's EKF (``controller.estimator: {type: ekf}``) for each
        joint's loss signature in its innovations (:mod:`toolbox.diagnosers.signature`):
        a loss shows there from its first sample, in the momentum only once the state
        estimate has followed it. The false-alarm rate is split evenly between this
        test and ``test``; an alarm of this test names the joint with the larger
        statistic ``innovation_confirm`` samples after the first crossing, with the
        signature's gain or the momentum's fit from the onset, whichever has the smaller
        variance, refined from the momentum ``settle`` s later.
    innovation_window : float
        s: the oldest onset the innovation test keeps (one hypothesis per sample).
    innovation_confirm : int
        Samples from the innovation test's first crossing to its alarm (0: at once).
    n_substeps : int or None
        RK4 sub-steps of the observer's sampled model per sample; None: the plant's
        (the model is then the plant's own step). Fewer make the model's sample
        cheaper (its cost grows with them) at a small model error: 1 instead of the
        plant's 4 on the URDF arms changes a fault-free sample's lost torque by far
        less than the readings' noise.
    compile : bool
        Compile the model's sample to C (see :mod:`toolbox.controllers.codegen`).
    """

    observer_gain: float = 25.0
    forgetting: float = 0.99
    false_alarm_rate: float = 0.01
    test: str = "glr"
    max_window: float = 2.0
    shift: float = 1.0
    warmup: float = 1.0
    noise_window: float = 2.0
    noise_floor: float = 0.05
    settle: float = 0.5
    identification: str = "readings"
    identification_window: float = 0.5
    fit_steps_per_sample: int | None = None
    bias: bool = False
    min_excitation: float = 2.0
    actuators: tuple[int, ...] | None = None
    inform_estimator: bool = True
    healthy_gain_std: float = 0.1
    innovation_test: bool = False
    innovation_window: float = 1.0
    innovation_confirm: int = 1
    n_substeps: int | None = None
    compile: bool = True

    def __post_init__(self):
        require(
            self.observer_gain > 0, "observer_gain", f"must be > 0 1/s, got {self.observer_gain}"
        )
        require(0 < self.forgetting <= 1, "forgetting", f"must be in (0, 1], got {self.forgetting}")
        require(self.false_alarm_rate > 0, "false_alarm_rate", "must be > 0 per hour")
        require(
            self.test in TESTS, "test", f"expected one of {', '.join(TESTS)}, got {self.test!r}"
        )
        require(self.max_window > 0, "max_window", f"must be > 0 s, got {self.max_window}")
        require(self.shift > 0, "shift", f"must be > 0, got {self.shift}")
        require(self.warmup >= 0, "warmup", f"must be >= 0 s, got {self.warmup}")
        require(self.noise_floor > 0, "noise_floor", f"must be > 0 N m, got {self.noise_floor}")
        require(self.settle >= 0, "settle", f"must be >= 0 s, got {self.settle}")
        require(
            self.identification in IDENTIFICATIONS,
            "identification",
            f"expected one of {', '.join(IDENTIFICATIONS)}, got {self.identification!r}",
        )
        require(
            self.identification_window > 0,
            "identification_window",
            f"must be > 0 s, got {self.identification_window}",
        )
        require(
            self.fit_steps_per_sample is None or self.fit_steps_per_sample >= 1,
            "fit_steps_per_sample",
            f"must be >= 1 (or null: the whole fit at once), got {self.fit_steps_per_sample}",
        )
        require(
            self.healthy_gain_std > 0,
            "healthy_gain_std",
            f"must be > 0, got {self.healthy_gain_std}",
        )
        require(self.noise_window > 0, "noise_window", f"must be > 0 s, got {self.noise_window}")
        require(
            self.n_substeps is None or self.n_substeps >= 1,
            "n_substeps",
            f"must be >= 1 (or null: the plant's), got {self.n_substeps}",
        )
        require(
            self.innovation_window > 0,
            "innovation_window",
            f"must be > 0 s, got {self.innovation_window}",
        )
        require(
            self.innovation_confirm >= 0,
            "innovation_confirm",
            f"must be >= 0 samples, got {self.innovation_confirm}",
        )
        require(self.min_excitation >= 0, "min_excitation", "must be >= 0 N m")
        if self.actuators is not None:
            require(
                len(self.actuators) >= 1
                and len(set(self.actuators)) == len(self.actuators)
                and all(a >= 0 for a in self.actuators),
                "actuators",
                f"must be distinct indices >= 0, got {list(self.actuators)}",
            )


class Momentum(Diagnoser):
    """Generalized-momentum observer of an arm plant (see the module docstring).

    Parameters
    ----------
    plant : Plant
        An arm with state [q, dq] whose :meth:`~toolbox.models.base.Plant.rigid_body_terms`
        gives M(q) and n(q, dq); its ``dt`` and ``n_substeps`` set the sampled model.
    settings : MomentumSettings, optional

    Raises
    ------
    ConfigError
        No key (the plant declares no rigid-body model) or ``actuators`` out of range.
    """

    def __init__(self, plant, settings: MomentumSettings | None = None):
        self.settings = s = MomentumSettings() if settings is None else settings
        terms = plant.rigid_body_terms()
        if terms is None or plant.n_x != 2 * plant.n_u:
            raise ConfigError(
                "", f"the momentum observer needs an arm with M(q) and n(q, dq); {plant!r} has none"
            )
        self.n_u = n = plant.n_u
        self.n_y = len(plant.output_index)
        self.output_index = tuple(plant.output_index)
        self.dt = plant.dt
        actuators = tuple(range(n)) if s.actuators is None else s.actuators
        if max(actuators) >= n:
            raise ConfigError("actuators", f"the plant has {n} actuators, got {list(actuators)}")
        self.actuators = actuators
        require(
            s.observer_gain * self.dt <= 1 + 1e-12,
            "observer_gain",
            f"must be <= 1/dt = {1 / self.dt:g} 1/s",
        )
        self._mass, self._bias = terms
        sample = self._build_sample(plant.n_substeps if s.n_substeps is None else s.n_substeps)
        momentum = self._build_momentum()
        sensitivity = self._build_sensitivity() if s.identification == "readings" else None
        if s.compile:
            sample = compile_function(sample, flags=FAST_FLAGS, hot=True)  # once per sample
            momentum = compile_function(momentum, flags=FAST_FLAGS)
            if sensitivity is not None:  # only in the samples of a fit: compiled for size
                sensitivity = compile_function(sensitivity, flags=FAST_FLAGS)
        self.sample_function = sample
        self.momentum_function = momentum
        self.sensitivity_function = sensitivity
        self._fit_samples = max(2, int(round(s.identification_window / self.dt)))
        self._last_momentum = None  # (x, p, ||M_i(q)||) of the last evaluation
        self.ekf = None  # an EKF with gain states to inform (bind)
        self._refresh_samples = max(10, int(round(s.settle / self.dt)))
        rate = s.false_alarm_rate / (2 if s.innovation_test else 1)  # per hour, per test
        if s.test == "cusum":
            n_tests = 2 * len(actuators)  # two-sided, per joint
            run_length = HOUR / self.dt * n_tests / rate
            self.threshold = cusum_threshold(s.shift, run_length)
        else:
            longest = int(np.floor(s.max_window / self.dt + 1e-9))
            require(longest >= 1, "max_window", f"must be >= one sample ({self.dt:g} s)")
            self.windows = tuple(2**j for j in range(int(np.log2(longest)) + 1))
            self._spans = np.array([2 * w + 1 for w in self.windows])
            self._weights = np.zeros((len(self.windows), self._spans[-1]))  # right-aligned
            for a, (window, span) in enumerate(zip(self.windows, self._spans)):
                self._weights[a, -span:] = broken_line_slope(window) / self.dt
            tracking = np.maximum(s.noise_window, 4 * self._spans * self.dt)
            self._rates = (self.dt / tracking)[:, None]
            tail = rate * self.dt / HOUR / (len(self.windows) * len(actuators))
            self.threshold = float(np.sqrt(chi2_threshold(tail)))
        self.ages = max(1, int(round(s.innovation_window / self.dt)))
        tail = rate * self.dt / HOUR / (self.ages * len(actuators))  # one-sided, per hypothesis
        self.innovation_threshold = float(np.sqrt(chi2_threshold(2 * tail)))
        self.filter = None  # the EKF whose innovations are tested (bind)
        self.signatures = None  # its SignatureBank
        self.reset(np.zeros(2 * n))

    def bind(self, ekf) -> Momentum:
        """Inform ``ekf`` of the identified gains when it estimates gains (and
        ``inform_estimator`` is set); with ``innovation_test``, test its innovations.

        Raises
        ------
        ConfigError
            ``innovation_test`` without an EKF in the loop.
        """
        from toolbox.estimators.ekf import EKF

        if self.settings.inform_estimator and getattr(ekf, "gains", ()):
            self.ekf = ekf
        if self.settings.innovation_test:
            if not isinstance(ekf, EKF):
                raise ConfigError(
                    "innovation_test",
                    "tests the EKF's innovations: set controller.estimator: {type: ekf}",
                )
            self.filter = ekf
            self.signatures = SignatureBank(ekf.n_z, self.actuators, self.ages)
        return self

    # -- model -------------------------------------------------------------------
    def _dynamics(self, state, torque):
        """d[q, dq]/dt of the plant's M(q) and n(q, dq) under the joint torque."""
        n = self.n_u
        q, dq = state[:n], state[n:]
        return ca.vertcat(dq, ca.solve(self._mass(q), torque - self._bias(state)))

    def _build_sample(self, n_substeps: int) -> ca.Function:
        """(x, u, g, b) -> (x_next, p_next, S_b): one sample of the model and its momentum."""
        n = self.n_u
        x = ca.SX.sym("x", 2 * n)
        u, g, b = (ca.SX.sym(name, n) for name in ("u", "g", "b"))
        # the plant's rule (toolbox.models.base.rk4, its sub-steps) on the plant's M and n
        x_next = rk4(self._dynamics, x, g * u + b, self.dt, n_substeps)
        p_next = self._mass(x_next[:n]) @ x_next[n:]
        return ca.Function(
            "momentum_sample", [x, u, g, b], [x_next, p_next, ca.jacobian(p_next, b)],
            ["x", "u", "g", "b"], ["x_next", "p_next", "S_b"],
        )  # fmt: skip

    def _build_sensitivity(self) -> ca.Function:
        """(x, tau) -> (x_next, d x_next / d[x, tau] (2 n, 3 n)): one RK4 step.

        The model of the fit to the readings (``identification: readings``) under the
        joint torque tau = g u + b: one RK4 step over the sample instead of the plant's
        sub-steps, for a fraction of their cost (on the 3-DOF URDF arm at 15 ms, one
        step instead of 20 moves a fitted gain by about 0.002). The sensitivity to g_j
        is the one to tau_j times u_j, to b_j the one to tau_j.
        """
        n = self.n_u
        x, tau = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n)
        x_next = rk4(self._dynamics, x, tau, self.dt, 1)
        return ca.Function(
            "momentum_sensitivity", [x, tau], [x_next, ca.jacobian(x_next, ca.vertcat(x, tau))],
            ["x", "tau"], ["x_next", "jac"],
        )  # fmt: skip

    def _build_momentum(self) -> ca.Function:
        n = self.n_u
        x = ca.SX.sym("x", 2 * n)
        mass = self._mass(x[:n])
        rows = ca.sqrt(ca.sum2(mass**2))  # ||M_i(q)||, kg m^2: the noise scale of w_i
        return ca.Function(
            "momentum", [x], [mass @ x[n:], rows], ["x"], ["p", "inertia"]
        )  # fmt: skip

    def momentum(self, x) -> np.ndarray:
        """p = M(q) dq (n_u,), kg m^2/s, of a state x (n_x,)."""
        return self._momentum(x)[0]

    def _momentum(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(p, ||M_i(q)||): the momentum and the norms of the inertia rows (n_u,), kg m^2,
        of the last state asked for again without a second evaluation."""
        x = np.asarray(x, float)
        last = self._last_momentum
        if last is None or not np.array_equal(last[0], x):
            p, rows = self.momentum_function(x)
            last = self._last_momentum = (x.copy(), np.asarray(p).ravel(), np.asarray(rows).ravel())
        return last[1].copy(), last[2].copy()

    def unexplained(self, x, u, x_next, g=None, b=None) -> np.ndarray:
        """tau_d (n_u,), N m: the joint torque the model (with g, b) misses from x to x_next.

        The solution of ``S_b tau_d = e`` (see the module docstring): the constant
        additive torque per joint that explains the momentum change over the sample,
        coupling of the joints within the sample included. g and b default to 1 and 0.
        """
        n = self.n_u
        g = np.ones(n) if g is None else g
        b = np.zeros(n) if b is None else b
        _, p_model, s_b = self.sample_function(x, u, g, b)
        e = self.momentum(x_next) - np.asarray(p_model).ravel()
        return np.linalg.solve(np.asarray(s_b), e)

    # -- run state ---------------------------------------------------------------
    def reset(self, x0) -> None:
        n = self.n_u
        self._x = np.asarray(x0, float).copy()
        self._inertia = np.ones(n)  # ||M_i(q)|| at the current estimate, kg m^2
        self._k = 0
        self.residual = np.zeros(n)  # r, N m
        self.loss = np.zeros(n)  # w of the last sample, N m
        self._var = np.full(n, np.nan)  # noise variance of w, N^2 m^2
        self._warm: list[np.ndarray] = []
        self._cusum = np.zeros((n, 2))  # (upper, lower) per joint
        self._since = np.zeros((n, 2), int)  # samples since each statistic was last 0
        self.alarmed = np.zeros(n, bool)
        n_theta = 2 if self.settings.bias else 1
        self._theta = np.tile(np.array([1.0, 0.0][:n_theta]), (n, 1))  # per joint: g (, b)
        self._cov = np.tile(np.eye(n_theta) * 1e2, (n, 1, 1))
        self._history: list[tuple[np.ndarray, np.ndarray]] = []  # (phi (n, n_theta), y (n,))
        self._events: list[dict] = []
        self._torque_std = np.zeros(n)
        self._hold_until = -np.inf  # s: the other joints' tests wait after an alarm
        self._refresh_at = np.full(n, -1)  # per joint: the sample its alarm's fit is refreshed
        self._onset = np.zeros(n, int)  # per joint: the sample its alarm's onset was put at
        self._trace: list[tuple] = []  # (x_hat(k), u(k), y(k + 1)) of the last samples
        self._fit = None  # the fit to the readings under way (a generator), if any
        self._crossed = None  # sample of the innovation test's first crossing, until its alarm
        self.innovation_statistic = np.zeros(n)  # max over onsets of the loss statistic
        if self.signatures is not None:
            self.signatures.clear()
        if self.settings.test == "glr":
            self._warm_lost = [np.zeros(n)]  # P_0, P_1, ...: sum of w dt, N m s
            self._warm_inertia: list[np.ndarray] = []  # ||M_i(q)|| at P_1, P_2, ...
            self._recent = None  # (longest span, n): the last P_k, once warm
            # (n_windows, n): spread of T_W / ||M_i(q)|| without a fault, (N m / kg m^2)^2
            self._window_var = None
            self._origin = np.zeros(n, int)  # per joint: the first sample a window may span
            self.statistic = np.zeros(n)  # max over windows of |T_W| / sigma_W

    def planned(self) -> tuple[np.ndarray, np.ndarray]:
        """(g, b) the model and the controller use: the estimates of alarmed joints, else 1, 0."""
        g = np.where(self.alarmed, self._theta[:, 0], 1.0)
        b = np.zeros(self.n_u)
        if self.settings.bias:
            b = np.where(self.alarmed, self._theta[:, 1], 0.0)
        return g, b

    def update(self, t, y, x_hat, u_applied) -> Diagnosis:
        """See :meth:`Diagnoser.update`; of a longer ``x_hat`` (a model with disturbance
        states) the plant's state [q, dq] comes first and the rest is not used."""
        x_hat = np.asarray(x_hat, float)[: 2 * self.n_u]
        diagnosis = self._diagnosis()
        if u_applied is None:
            self._x = x_hat.copy()
            return diagnosis
        s, n = self.settings, self.n_u
        u = np.asarray(u_applied, float)
        g_plan, b_plan = self.planned()
        tau_d = self.unexplained(self._x, u, x_hat, g_plan, b_plan)
        if s.identification == "readings":
            self._trace.append((self._x.copy(), u.copy(), np.asarray(y, float).copy()))
            del self._trace[: max(0, len(self._trace) - self._fit_samples)]
        self._inertia = self._momentum(x_hat)[1]  # the noise scale of w (evaluated above)
        self._x = x_hat.copy()
        self._k += 1
        loss = -(tau_d + (g_plan - 1) * u + b_plan)  # (1 - g) u - b, N m
        previous, self.loss = self.loss, loss
        self.residual = self.residual + s.observer_gain * self.dt * (loss - self.residual)
        # identification data per joint: g_i u_i (+ b_i) = tau_d,i + g_hat_i u_i + b_hat_i
        phi = u[:, None] if not s.bias else np.stack([u, np.ones(n)], axis=1)
        target = tau_d + g_plan * u + b_plan
        self._history.append((phi, target))
        keep = max(int(round(s.noise_window / self.dt)), self._refresh_samples)
        del self._history[: max(0, len(self._history) - keep)]
        for i in range(n):
            self._rls(i, phi[i], target[i])
            if self._refresh_at[i] != self._k:
                continue
            if s.identification == "readings":
                self._fit = self._fit_to_readings(i, self._k - self._onset[i])
            else:
                self._refit(i, self._refresh_samples)
        if self._fit is not None:
            self._advance_fit(s.fit_steps_per_sample)
        self._noise(loss - previous)
        alarms = int(self.alarmed.sum())
        if s.test == "glr":
            self._glr(t, loss)
        elif t >= s.warmup - 1e-9 and np.all(np.isfinite(self._var)):
            self._test(t, loss)
        if self.signatures is not None:
            self._innovation_test(t, u, raised=self.alarmed.sum() > alarms)
        if self.ekf is not None and self.alarmed.any():
            # an alarmed joint at its identified gain, a diagnosed one without an alarm
            # at 1 (the test holds it healthy), each with its estimate's variance
            joints = np.asarray(self.actuators)
            values = np.where(self.alarmed[joints], self._theta[joints, 0], 1.0)
            variance = np.maximum(self._var[joints] * self._cov[joints, 0, 0], 1e-12)
            healthy = np.maximum(variance, self.settings.healthy_gain_std**2)
            variance = np.where(self.alarmed[joints], variance, healthy)
            self.ekf.observe_gains(joints, values, variance)
            self._x = self.ekf.z[: 2 * n].copy()  # the state the filter now holds
        return self._diagnosis()

    # -- identification ----------------------------------------------------------
    def _rls(self, i: int, phi: np.ndarray, y: float) -> None:
        lam = self.settings.forgetting
        p, theta = self._cov[i], self._theta[i]
        gain = p @ phi / (lam + phi @ p @ phi)
        self._theta[i] = theta + gain * (y - phi @ theta)
        self._cov[i] = (p - np.outer(gain, phi @ p)) / lam

    def _refit(self, i: int, samples: int) -> None:
        """Least squares of joint i over its last ``samples`` samples (at least 2)."""
        data = self._history[-max(2, samples) :]
        phi = np.array([d[0][i] for d in data])
        y = np.array([d[1][i] for d in data])
        lam = self.settings.forgetting
        weights = lam ** np.arange(len(y))[::-1]
        info = (phi * weights[:, None]).T @ phi + 1e-6 * np.eye(phi.shape[1])
        self._theta[i] = np.linalg.solve(info, (phi * weights[:, None]).T @ y)
        self._cov[i] = np.linalg.inv(info)
        self._torque_std[i] = float(np.std(phi[:, 0]))

    def _advance_fit(self, steps: int | None) -> bool:
        """Run the fit under way for ``steps`` model steps (None: to its end); True once
        it ended and was taken."""
        for _ in itertools.count() if steps is None else range(steps):
            try:
                next(self._fit)
            except StopIteration as done:
                self._fit = None
                return bool(done.value)
        return False

    def _fit_to_readings(self, i: int, samples: int):
        """Output-error least squares of the alarmed joints' g (and b) on the last readings.

        A generator that yields after each model step (one sample of a replay of the
        window) and returns whether the fit was taken. Over the last ``samples``
        samples (joint i's since its alarm's onset, at most ``identification_window``),
        the initial state and g_j (b_j with ``bias``) of joint i and every alarmed joint
        j are fitted by Gauss-Newton, with the step halved until the squared error
        falls, so that the model (one RK4 step per sample), run from that state with the
        held torques and the other joints' (g, b) = (1, 0), gives the readings. Fitting the joints
        together keeps a second fault, which started within the first one's window
        before its own alarm, from biasing the first one's gain for good. The fit's
        variance is the residuals' spread times (J^T J)^-1. It is not taken over fewer
        readings than parameters, or when it finds no descent before converging (the
        estimates stay as they were); after :data:`_FIT_ITERATIONS` steps it is taken
        where it stands. The window is the one of the sample the fit starts in; an
        alarm meanwhile leaves it running (that joint's own fit, of every alarmed joint,
        starts ``settle`` s later and takes its place if it is still running then), a
        withdrawal ends it.
        """
        trace = self._trace[-max(1, min(samples, self._fit_samples)) :]
        n, n_theta = self.n_u, self._theta.shape[1]
        joints = np.union1d(np.flatnonzero(self.alarmed), [i]).astype(int)
        n_p = 2 * n + n_theta * len(joints)
        full = len(trace[0][2]) == 2 * n  # readings of the whole state, or of the angles
        rows = list(range(2 * n)) if full else list(self.output_index)
        if len(trace) * len(rows) <= n_p:
            return False
        g, b = self.planned()
        params = np.concatenate([trace[0][0], self._theta[joints].ravel()])  # x0, (g_j, b_j)
        columns = 2 * n + joints  # of d x_next / d[x, tau]: tau_j of each fitted joint

        def replay(params):
            """(residuals, their Jacobian in params) of the readings, or None if not
            finite; a generator that yields after each sample."""
            theta = params[2 * n :].reshape(len(joints), n_theta)
            g[joints] = theta[:, 0]
            if n_theta == 2:
                b[joints] = theta[:, 1]
            x, sens = params[: 2 * n], np.hstack([np.eye(2 * n), np.zeros((2 * n, n_p - 2 * n))])
            jacobian, residual = [], []
            for _x_hat, u, y in trace:
                x, step = self.sensitivity_function(x, g * u + b)
                x, step = np.asarray(x).ravel(), np.asarray(step)
                by_torque = step[:, columns]  # d x_next / d tau_j
                sens = step[:, : 2 * n] @ sens
                if n_theta == 1:
                    sens[:, 2 * n :] += by_torque * u[joints]
                else:  # (g_j, b_j) side by side
                    sens[:, 2 * n :: 2] += by_torque * u[joints]
                    sens[:, 2 * n + 1 :: 2] += by_torque
                jacobian.append(sens[rows])
                residual.append(y - x[rows])
                yield
            residual, jacobian = np.concatenate(residual), np.vstack(jacobian)
            if not (np.all(np.isfinite(residual)) and np.all(np.isfinite(jacobian))):
                return None
            return residual, jacobian

        fit = yield from replay(params)
        if fit is None:
            return False
        for _ in range(_FIT_ITERATIONS):
            residual, jacobian = fit
            delta = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
            if np.max(np.abs(delta[2 * n :])) < _FIT_TOLERANCE:
                break  # converged
            for _halving in range(_FIT_ITERATIONS):
                trial = yield from replay(params + delta)
                if trial is not None and trial[0] @ trial[0] < residual @ residual:
                    break
                delta = delta / 2
            else:
                return False
            params, fit = params + delta, trial
        residual, jacobian = fit
        spread = residual @ residual / (len(residual) - n_p)
        cov = spread * np.linalg.pinv(jacobian.T @ jacobian)[2 * n :, 2 * n :]
        for a, j in enumerate(joints):
            block = slice(a * n_theta, (a + 1) * n_theta)
            noise = self._var[j] if np.isfinite(self._var[j]) and self._var[j] > 0 else 1.0
            self._theta[j] = params[2 * n :][block]
            self._cov[j] = cov[block, block] / noise  # the least squares' units
            self._torque_std[j] = float(np.std([u[j] for _x, u, _y in trace]))
        return True

    # -- detection ---------------------------------------------------------------
    def _noise(self, difference: np.ndarray) -> None:
        """Track the variance of w from its first differences (robust to a step in w)."""
        s = self.settings
        warm = int(round(min(s.warmup, s.noise_window) / self.dt))
        if np.any(np.isnan(self._var)):
            self._warm.append(difference**2 / 2)
            if len(self._warm) >= max(warm, 2):
                self._var = np.median(self._warm, axis=0) / 0.455  # chi2(1) median
                self._warm = []
            return
        limit = 16 * self._var  # clip at 4 sigma: a fault's step does not inflate the noise
        a = self.dt / s.noise_window
        self._var = (1 - a) * self._var + a * np.minimum(difference**2 / 2, limit)

    def _glr(self, t: float, loss: np.ndarray) -> None:
        """The broken-line test over the bank of windows (see the module docstring)."""
        s, k = self.settings, self._k
        latest = self._recent[-1] if self._window_var is not None else self._warm_lost[-1]
        lost = latest + loss * self.dt  # P_k, N m s
        if self._window_var is None:  # warming up: keep every P_k
            self._warm_lost.append(lost)
            self._warm_inertia.append(self._inertia)
            if t < s.warmup - 1e-9 or k < self._spans[0] + 9:  # ten fits of the shortest
                return
            self._start_windows()
        else:
            self._recent[:-1] = self._recent[1:]
            self._recent[-1] = lost
        if t < self._hold_until - 1e-9:  # the held joints' windows start after the hold
            self._origin = np.where(self.alarmed, self._origin, k)
        estimate = self._weights @ self._recent  # T_W, N m, (n_windows, n)
        valid = k - self._spans[:, None] + 1 >= self._origin[None, :]
        sigma = np.maximum(np.sqrt(self._window_var) * self._inertia, s.noise_floor)
        z = np.where(valid, np.abs(estimate) / sigma, 0.0)
        calm = valid & (z < _GATE)
        scaled = (estimate / self._inertia) ** 2 / _GATE_VARIANCE
        tracked = (1 - self._rates) * self._window_var + self._rates * scaled
        self._window_var = np.where(calm, tracked, self._window_var)
        self.statistic = z.max(axis=0)
        for i in self.actuators:
            if self.alarmed[i] or self.statistic[i] <= self.threshold:
                continue
            self._raise(i, t, self.windows[int(np.argmax(z[:, i]))])  # from the onset
            self._origin = np.where(self.alarmed, self._origin, k)
            break  # the other joints are held from now

    def _start_windows(self) -> None:
        """Noise of each window from the warm-up, then keep only the last samples.

        The spread of T_W / ||M_i(q)|| ((n_windows, n), q at each fit's last sample) is
        measured (median of its square / 0.455, the chi^2(1) median) on the windows that
        the warm-up holds three times over, and the shortest; each longer window starts
        at half the variance of the one before it, as independent samples of w would
        give, and is then tracked.
        (Measured on the 2-DOF arm with noisy encoders and the EKF, the spread falls
        2 to 4 times per doubling, so these starts are cautious.)
        """
        history = np.asarray(self._warm_lost)  # (k + 1, n): P_0 .. P_k
        inertia = np.asarray(self._warm_inertia)  # (k, n): at P_1 .. P_k
        variance = np.zeros((len(self.windows), self.n_u))
        for a, span in enumerate(self._spans):
            if a == 0 or len(history) >= 3 * span:
                fits = np.lib.stride_tricks.sliding_window_view(history, span, axis=0)
                slopes = fits @ self._weights[a, -span:] / inertia[span - 2 :]  # (fits, n)
                variance[a] = np.median(slopes**2, axis=0) / 0.455
            else:
                variance[a] = variance[a - 1] / 2
        self._window_var = variance
        longest = self._weights.shape[1]
        padded = np.vstack([np.repeat(history[:1], max(0, longest - len(history)), 0), history])
        self._recent = padded[-longest:].copy()  # P over the longest window's span
        self._warm_lost, self._warm_inertia = [], []

    def _test(self, t: float, loss: np.ndarray) -> None:
        k = self.settings.shift / 2
        z = loss / np.maximum(np.sqrt(self._var), self.settings.noise_floor)
        holding = t < self._hold_until - 1e-9
        for i in self.actuators:
            if holding and not self.alarmed[i]:
                self._cusum[i] = 0.0
                self._since[i] = 0
                continue
            upper = max(0.0, self._cusum[i, 0] + z[i] - k)
            lower = max(0.0, self._cusum[i, 1] - z[i] - k)
            self._since[i] = np.where([upper > 0, lower > 0], self._since[i] + 1, 0)
            self._cusum[i] = upper, lower
            if self.alarmed[i] or max(upper, lower) <= self.threshold:
                continue
            holding = True
            side = 0 if upper > lower else 1
            self._raise(i, t, int(self._since[i, side]))

    def _innovation_test(self, t: float, u: np.ndarray, raised: bool) -> None:
        """The loss signatures in the filter's innovations (``innovation_test``).

        The hypotheses of alarmed joints, of joints held after an alarm and of every
        joint in the sample of another test's alarm are dropped; an alarm follows
        ``innovation_confirm`` samples after the first crossing of the threshold, on
        the joint with the larger statistic then, with the signature's gain (or the
        momentum's fit, see :meth:`_raise`).
        """
        step, bank = self.filter.last_step, self.signatures
        if step is None or not step["predicted"]:
            return
        if all(np.all(np.isfinite(step[key])) for key in ("F", "F_u", "K", "S", "innovation")):
            bank.update(step, self.filter.H, u)
        alarmed = self.alarmed[bank.actuators]
        held = t < self._hold_until - 1e-9
        if raised or held:
            bank.clear()
            self._crossed = None
        else:
            bank.clear(np.flatnonzero(alarmed))
        statistic = bank.statistic()  # (ages, n_a)
        best = statistic.max(axis=0)
        self.innovation_statistic = np.zeros(self.n_u)
        self.innovation_statistic[bank.actuators] = best
        if t < self.settings.warmup - 1e-9 or alarmed.all():
            return
        if self._crossed is None and best.max() > self.innovation_threshold:
            self._crossed = self._k
        if self._crossed is None or self._k < self._crossed + self.settings.innovation_confirm:
            return
        column = int(np.argmax(np.where(alarmed, -np.inf, best)))
        age = int(np.argmax(statistic[:, column]))
        i = int(bank.actuators[column])
        information = bank.information()[age, column]
        self._crossed = None
        self._raise(i, t, age + 1, gain=(1 + bank.loss()[age, column], information))
        bank.clear()

    def _raise(self, i: int, t: float, onset: int, gain=None) -> None:
        """Alarm on joint i at t (s): hold the others, fit g from ``onset`` samples back;
        ``gain`` (g, its Fisher information), from the innovation test, replaces that
        fit when its variance is the smaller.

        The fit is made again ``settle`` s later (at least 10 samples), from the
        readings since the onset or the lost torque since the alarm
        (``identification``): the first samples after the onset carry the state
        estimate's lag, and hold less of the loss than the later ones.
        """
        self.alarmed[i] = True
        self._onset[i] = self._k - onset
        self._hold_until = t + self.settings.settle
        self._refit(i, onset)
        noise = self._var[i] if np.isfinite(self._var[i]) else 1.0
        if gain is not None and 1.0 / max(gain[1], 1e-300) < noise * self._cov[i, 0, 0]:
            # the signature's estimate is the better one (a joint with little torque
            # has a tiny signature and a poor one): the least squares go on from it,
            # with its variance 1 / information in the recursion's units
            self._theta[i] = np.array([gain[0], 0.0][: self._theta.shape[1]])
            self._cov[i] = np.eye(self._theta.shape[1]) / max(gain[1] * noise, 1e-12)
        self._refresh_at[i] = self._k + self._refresh_samples
        self._events.append(
            {
                "type": "fault_alarm",
                "actuator": int(i),
                "time": round(t, 9),
                "gain": float(self._theta[i, 0]),
            }
        )

    def withdraw(self, i: int) -> None:
        """Take back the alarm on joint i: another cause explains its residual (a sensor).

        The joint is healthy again (g 1, b 0, its CUSUM restarted), its last alarm
        event is dropped and the other joints' tests are no longer held.
        """
        n_theta = self._theta.shape[1]
        self.alarmed[i] = False
        self._cusum[i] = 0.0
        self._since[i] = 0
        self._theta[i] = np.array([1.0, 0.0][:n_theta])
        self._cov[i] = np.eye(n_theta) * 1e2
        self._hold_until = -np.inf
        self._refresh_at[i] = -1
        self._fit = None  # a fit under way may hold this joint: it would put its gain back
        if self.settings.test == "glr":
            self._origin[i] = self._k
        mine = [k for k, e in enumerate(self._events) if e["actuator"] == i]
        if mine:
            del self._events[mine[-1]]

    # -- report ------------------------------------------------------------------
    def _diagnosis(self) -> Diagnosis:
        n, s = self.n_u, self.settings
        residual = np.full(n, np.nan)
        residual[list(self.actuators)] = self.residual[list(self.actuators)]
        bias = self._theta[:, 1].copy() if s.bias else np.zeros(n)
        bias_var = self._cov[:, 1, 1].copy() if s.bias else np.full(n, np.nan)
        return Diagnosis(
            residual=residual,
            alarm=self.alarmed.copy(),
            effectiveness=self.planned()[0],
            effectiveness_var=self._cov[:, 0, 0].copy(),
            bias=bias,
            bias_var=bias_var,
            sensor_alarm=np.zeros(self.n_y, bool),
        )

    def identifiable(self) -> np.ndarray:
        """Per joint: whether g (and b) were separable at the alarm's refit (torque varied)."""
        if not self.settings.bias:
            return np.ones(self.n_u, bool)
        return self._torque_std >= self.settings.min_excitation

    def events(self) -> list[dict]:
        return list(self._events)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """``residual`` (n_u,) N m, ``residual_std`` (n_u,) N m, ``gain_rls`` (n_u,): the
        least-squares effectiveness, alarmed or not; and the test's statistic (n_u,),
        an alarm above :attr:`threshold`: ``glr`` (max over the windows of
        |T_W| / sigma_W) or ``cusum`` (the larger one-sided CUSUM); with
        ``innovation_test`` also ``innovation_glr`` (n_u,), the max over the onsets of
        the loss statistic, against :attr:`innovation_threshold`."""
        if self.settings.test == "glr":
            statistic = {"glr": self.statistic.copy()}
        else:
            statistic = {"cusum": self._cusum.max(axis=1)}
        if self.settings.innovation_test:
            statistic["innovation_glr"] = self.innovation_statistic.copy()
        return {
            "gain_rls": self._theta[:, 0].copy(),
            "residual": self.residual.copy(),
            "residual_std": np.sqrt(self._var),
            **statistic,
        }

    def __repr__(self) -> str:
        return f"Momentum(actuators={list(self.actuators)}, threshold={self.threshold:.2f})"


def build(settings: MomentumSettings, plant, controller) -> Momentum:
    """Diagnoser factory of the registry (``diagnoser: {type: momentum}``)."""
    if plant is None:
        raise ConfigError("type", "the momentum observer needs the plant's model")
    return Momentum(plant, settings)


ENTRY = Entry(build, MomentumSettings)
"""Registered as diagnoser ``momentum`` (entry point in setup.cfg)."""
