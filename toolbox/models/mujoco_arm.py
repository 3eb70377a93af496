"""A fixed-base arm simulated by MuJoCo (optional extra ``mujoco``), its model from a URDF.

The plant steps MuJoCo; its symbolic equations, which the analytic predictor, the LQR,
the EKF and the training's statics use, are those of a *nominal* :class:`UrdfArm`.
So the controller's model is no longer the plant's own equations. mujoco is imported
when a plant is built, not with this module: the toolbox works without the extra.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.config_loader import resolve_path
from toolbox.models.base import Plant
from toolbox.models.faults import ActuatorFault
from toolbox.models.urdf_arm import UrdfArm

#: Lower bound on body masses (kg) and inertias (kg m^2) in MuJoCo, which rejects a
#: moving body without rotational inertia (the point masses of arm2dof.urdf).
MIN_INERTIA = 1e-12


def import_mujoco():
    """The mujoco module; ImportError with the install command if the extra is missing."""
    try:
        import mujoco
    except ImportError as error:
        raise ImportError(
            f"the mujoco plant needs the mujoco extra (pip install 'ftnmpc[mujoco]'): {error}"
        ) from None
    return mujoco


class MujocoArm(Plant):
    """Fixed-base arm of hinge joints, stepped by MuJoCo, with a nominal :class:`UrdfArm`.

    State ``[q (n), dq (n)]`` (rad, rad/s), input the joint torques (n,) in N m (applied
    as generalized forces, ``qfrc_applied``; the model's actuators get no control),
    outputs the joint angles, as :class:`UrdfArm`. Each sample MuJoCo takes
    ``n_substeps`` RK4 steps of ``dt / n_substeps`` with the torque held, after the
    actuator faults (:meth:`Plant.step`). MuJoCo's model is the file as written, except:
    gravity ``gravity`` m/s^2 along world -z; every constraint off (joint limits,
    contacts, friction loss, equalities), as the URDF arm has none; no automatic reset
    on divergence; masses and inertias below :data:`MIN_INERTIA` raised to it. A URDF
    loses its geometry (meshes need not exist) and takes its inertias from
    ``<inertial>`` only, as UrdfArm does; its ``<dynamics damping>`` is MuJoCo's joint
    damping and its armature is 0.

    A ``lock`` fault (:class:`~toolbox.models.joint_lock.LockFault`) is simulated by
    MuJoCo too (:meth:`simulate_locked`): at every RK4 stage MuJoCo's control callback
    adds to the locked joints the torque that gives them their prescribed
    acceleration, from MuJoCo's own mass matrix and forces at that stage, so that the
    others carry the lock's reaction as the reduced model. On the shipped arms this
    agrees with :class:`UrdfArm`'s lock to 1e-9 rad over 1 s (tests/models/test_joint_lock.py).

    Parameters
    ----------
    model : str or Path
        MuJoCo model: an MJCF ``.xml`` or a URDF file.
    nominal : str or Path, optional
        URDF of the controller's equations (:meth:`rhs_symbolic`); ``model`` by
        default if that is a URDF, required for an MJCF model.
    joints : sequence of str, optional
        Joint order, base to tip; the model's joints in order by default. Every
        joint of the model must be a hinge and be listed (MuJoCo locks none).
    gravity : float
        m/s^2, for MuJoCo and the nominal model.
    viscous_friction : sequence of float, optional
        N m s/rad per joint, for both; MuJoCo's joint damping and the nominal URDF's
        ``<dynamics damping>`` by default.
    dt, faults, n_substeps
        As :class:`UrdfArm`.

    Attributes
    ----------
    model_file : Path
        The resolved MuJoCo model.
    nominal : UrdfArm
        The controller's model (healthy); its limits are this plant's.
    frames : tuple of str
        The nominal URDF's links (:meth:`frame_position` is the nominal arm's).
    damping : ndarray (n,)
        MuJoCo's joint damping, N m s/rad.
    """

    def __init__(
        self,
        model: str | Path,
        nominal: str | Path | None = None,
        joints: Sequence[str] | None = None,
        gravity: float = 9.81,
        viscous_friction: Sequence[float] | None = None,
        dt: float = 0.015,
        faults: Sequence[ActuatorFault] = (),
        n_substeps: int = 20,
    ):
        mujoco = import_mujoco()
        self.model_file = Path(model).expanduser().resolve()
        if not self.model_file.is_file():
            raise ValueError(f"MuJoCo model file not found: {self.model_file}")
        is_urdf = self.model_file.suffix.lower() == ".urdf"
        if nominal is None and not is_urdf:
            raise ValueError(
                f"{self.model_file}: an MJCF model needs `nominal`, a URDF of the same arm "
                "for the controller's equations"
            )
        if not np.isfinite(gravity):
            raise ValueError(f"gravity must be a finite number in m/s^2, got {gravity!r}")
        self._mj = mujoco
        self.model = _compile(mujoco, self.model_file, is_urdf)
        self.joint_names = _hinge_chain(mujoco, self.model, self.model_file, joints)
        n = len(self.joint_names)
        self.nominal = UrdfArm(
            self.model_file if nominal is None else Path(nominal).expanduser(),
            joints=self.joint_names,
            gravity=gravity,
            viscous_friction=viscous_friction,
            dt=dt,
            n_substeps=1,  # only its equations are used
        )
        ids = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joint_names
        ]
        self._qpos = self.model.jnt_qposadr[ids].copy()
        self._dof = self.model.jnt_dofadr[ids].copy()
        if viscous_friction is not None:
            self.model.dof_damping[self._dof] = self.nominal.damping
        self.damping = self.model.dof_damping[self._dof].copy()
        self.gravity = float(gravity)
        self.state_labels = self.nominal.state_labels
        self.state_units = self.nominal.state_units
        self.input_labels = self.nominal.input_labels
        self.input_units = self.nominal.input_units
        self.output_labels = self.nominal.output_labels
        self.output_index = tuple(range(n))
        self.frames = self.nominal.frames
        super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)
        options = self.model.opt
        options.gravity[:] = (0.0, 0.0, -self.gravity)
        options.integrator = mujoco.mjtIntegrator.mjINT_RK4
        options.timestep = self.dt / self.n_substeps
        options.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        options.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        # MuJoCo replaces the nominal equations the base class compiled for the numeric paths
        self.rhs_function = _NumericFunction("mujoco_rhs", self, self.accelerations)
        self.step_function = _NumericFunction("mujoco_step", self, self.simulate)

    @cached_property
    def lock_step_function(self) -> ca.Function:
        """MuJoCo's sample with locked joints, ``(x, u, free, accel) -> x_next`` (numeric only).

        :meth:`simulate_locked` as a CasADi function with the inputs of
        :attr:`Plant.lock_step_function`; no derivatives.
        """
        return _NumericFunction("mujoco_lock_step", self, self.simulate_locked, lock=True)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Torque bounds (lo (n_u,), hi (n_u,)) in N m, the nominal URDF's ``<limit effort>``."""
        return self.nominal.input_limits

    def rhs_symbolic(self, x, u):
        """The nominal :class:`UrdfArm`'s dx/dt (CasADi), not MuJoCo's: the controller's model."""
        return self.nominal.rhs_symbolic(x, u)

    def rigid_body_terms(self):
        """The nominal :class:`UrdfArm`'s ``mass(q)`` and ``bias(x)``, not MuJoCo's."""
        return self.nominal.rigid_body_terms()

    def _frame_pose(self, frame: str, q):
        """The nominal :class:`UrdfArm`'s forward kinematics of ``frame`` (its links);
        MuJoCo places the same bodies there."""
        return self.nominal._frame_pose(frame, q)

    def holding_torque(self, q) -> np.ndarray:
        """The nominal model's torques (N m, (n,)) that hold the arm still at angles q (rad)."""
        return self.nominal.holding_torque(q)

    def accelerations(self, x, tau) -> np.ndarray:
        """MuJoCo's dx/dt = [dq, ddq], (n_x,), at state x (n_x,) under joint torques tau (n,)."""
        self._load(x, tau)
        self._mj.mj_forward(self.model, self.data)
        return np.concatenate([x[self.n_joints :], self.data.qacc[self._dof]])

    def simulate(self, x, tau) -> np.ndarray:
        """State (n_x,) after one sample of MuJoCo from x (n_x,) with torques tau (n,) held."""
        self._load(x, tau)
        self._mj.mj_step(self.model, self.data, nstep=self.n_substeps)
        return np.concatenate([self.data.qpos[self._qpos], self.data.qvel[self._dof]])

    def simulate_locked(self, x, tau, free, accel) -> np.ndarray:
        """State (n_x,) after one sample of MuJoCo with the joints ``free == 0`` locked.

        Parameters
        ----------
        x : array (n_x,)
            State at the sample's start, [rad, rad/s].
        tau : array (n,)
            Joint torques held over the sample, N m.
        free : array (n,)
            1 for a joint that moves, 0 for a locked one.
        accel : array (n,)
            Prescribed acceleration of the locked joints, rad/s^2 (0: held at rest).

        Notes
        -----
        At every stage of MuJoCo's RK4 (its control callback, called after the mass
        matrix, bias and passive forces of the stage and before the accelerations),
        the locked joints L get the torque ``r`` solving ``(M^-1)_LL r = a_L -
        (M^-1 f)_L`` on top of ``tau``, with M and f (passive minus bias plus applied
        forces) MuJoCo's: their acceleration is then the prescribed one and the
        other joints move as the reduced model. The callback is MuJoCo's global one
        (one per process): it is set for this call only and the previous one put
        back, so two threads must not step locked MuJoCo arms at once (the campaigns
        run one thread per worker process).
        """
        mujoco, model = self._mj, self.model
        locked = np.flatnonzero(np.asarray(free) == 0)
        dofs = self._dof[locked]
        target = np.asarray(accel, float)[locked]
        unit = np.zeros((len(locked), model.nv))
        unit[np.arange(len(locked)), dofs] = 1.0
        response = np.empty_like(unit)  # rows of M^-1 of the locked joints
        drift = np.empty((1, model.nv))  # M^-1 f, without the lock
        applied = np.zeros(model.nv)
        applied[self._dof] = tau

        def constrain(model, data):
            data.qfrc_applied[:] = applied
            force = data.qfrc_passive - data.qfrc_bias + applied
            mujoco.mj_solveM(model, data, drift, force[None, :])
            mujoco.mj_solveM(model, data, response, unit)
            reaction = np.linalg.solve(response[:, dofs], target - drift[0, dofs])
            data.qfrc_applied[dofs] += reaction

        self._load(x, tau)
        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(constrain)
        try:
            mujoco.mj_step(model, self.data, nstep=self.n_substeps)
        finally:
            mujoco.set_mjcb_control(previous)
        return np.concatenate([self.data.qpos[self._qpos], self.data.qvel[self._dof]])

    def _load(self, x, tau) -> None:
        self._mj.mj_resetData(self.model, self.data)
        n = self.n_joints
        self.data.qpos[self._qpos] = x[:n]
        self.data.qvel[self._dof] = x[n:]
        self.data.qfrc_applied[self._dof] = tau

    def __repr__(self) -> str:
        return (
            f"MujocoArm({str(self.model_file)!r}, nominal={str(self.nominal.urdf)!r}, "
            f"joints={list(self.joint_names)}, gravity={self.gravity}, dt={self.dt}, "
            f"faults={list(self.faults)})"
        )


def _compile(mujoco, path: Path, is_urdf: bool):
    """The MjModel of ``path``; a URDF without geometry, its inertias from ``<inertial>``."""
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        if is_urdf:
            for element in list(spec.geoms) + list(spec.meshes):
                spec.delete(element)
            spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        spec.compiler.boundmass = max(spec.compiler.boundmass, MIN_INERTIA)
        spec.compiler.boundinertia = max(spec.compiler.boundinertia, MIN_INERTIA)
        return spec.compile()
    except ValueError as error:  # mujoco's parse and compile errors
        message = " ".join(str(error).split())
        raise ValueError(f"{path}: MuJoCo cannot load it ({message})") from None


def _hinge_chain(mujoco, model, path: Path, joints: Sequence[str] | None) -> tuple[str, ...]:
    """The joint names in state order, checked: all hinges, each of the model's once."""
    names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) or f"#{i}" for i in range(model.njnt)
    ]
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    others = [name for i, name in enumerate(names) if model.jnt_type[i] != hinge]
    if others:
        raise ValueError(f"{path}: joints {others} are not hinges; MujocoArm needs hinge joints")
    if not names:
        raise ValueError(f"{path}: the model has no joint to actuate")
    chosen = list(names if joints is None else joints)
    if sorted(chosen) != sorted(names):
        raise ValueError(
            f"{path}: joints {chosen} must list each of the model's joints {names} once "
            "(MuJoCo locks none)"
        )
    return tuple(chosen)


class _NumericFunction(ca.Callback):
    """``f(x (n_x,), u (n_u,), g (n_u,))`` of a MujocoArm as a CasADi function (numeric only).

    Stands in for the base class's ``rhs_function`` and ``step_function`` (same inputs:
    the torque is ``g * u``), so that batch users (``step_function.map(n)``, the
    training data) simulate MuJoCo. No derivatives. ``lock``: the inputs of
    ``lock_step_function`` instead, ``(x, u, free, accel)``, passed on as they are.
    """

    def __init__(self, name: str, arm: MujocoArm, method, lock: bool = False):
        ca.Callback.__init__(self)
        self._names = ("x", "u", "free", "accel") if lock else ("x", "u", "g")
        self._sizes = (arm.n_x,) + (arm.n_u,) * (len(self._names) - 1)
        self._lock = lock
        self._n_out = arm.n_x
        self._method = method
        self.construct(name, {})

    def get_n_in(self):
        return len(self._sizes)

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return self._names[i]

    def get_name_out(self, i):
        return "dx" if self.name() == "mujoco_rhs" else "x_next"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self._n_out, 1)

    def eval(self, args):
        values = [np.asarray(a, float).ravel() for a in args]
        if self._lock:
            return [ca.DM(self._method(*values))]
        x, u, g = values
        return [ca.DM(self._method(x, g * u))]


@dataclass(frozen=True)
class MujocoArmSettings:
    """Config of a MuJoCo plant (``plant: {type: mujoco, params: {model: FILE, ...}}``).

    Attributes
    ----------
    model : str
        MJCF (.xml) or URDF file, relative to the config file's folder unless absolute.
    nominal : str, optional
        URDF of the controller's equations (same rule for relative paths); ``model``
        by default if it is a URDF.
    joints : tuple of str, optional
        Joint order, base to tip; the model's by default.
    gravity : float
        m/s^2 along -z.
    viscous_friction : tuple of float, optional
        N m s/rad per joint; the files' damping by default.
    """

    model: str
    nominal: str | None = None
    joints: tuple[str, ...] | None = None
    gravity: float = 9.81
    viscous_friction: tuple[float, ...] | None = None

    def build(self, ctx) -> MujocoArm:
        """Plant ``mujoco``: :func:`mujoco_arm` with the context's dt, faults, sub-steps, folder."""
        return mujoco_arm(self, ctx.dt, ctx.faults, ctx.n_substeps, ctx.base_dir)


def mujoco_arm(
    settings: MujocoArmSettings,
    dt: float,
    faults: Sequence[ActuatorFault] = (),
    n_substeps: int = 20,
    base_dir: str | Path | None = None,
) -> MujocoArm:
    """Registry factory: the :class:`MujocoArm` of ``settings``.

    Relative files are taken from ``base_dir`` (the config file's folder). Without
    mujoco installed: ValueError (the config loader's ``plant: ...`` error).
    """

    try:
        import_mujoco()
    except ImportError as error:
        raise ValueError(str(error)) from None
    return MujocoArm(
        resolve_path(settings.model, base_dir),
        nominal=None if settings.nominal is None else resolve_path(settings.nominal, base_dir),
        joints=settings.joints,
        gravity=settings.gravity,
        viscous_friction=settings.viscous_friction,
        dt=dt,
        faults=faults,
        n_substeps=n_substeps,
    )
