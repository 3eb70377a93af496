"""Reference profiles of the outputs: steps, waypoint trajectories, sines, recorded paths,
and end-effector paths.

A reference (a registered ``references`` entry) is a frozen dataclass deriving from
:class:`Reference`: angles ``sample(t)`` (rad) and their ``velocity(t)`` (rad/s) at any
times, the ``segment_times`` its metrics are given per, and the checks against the
plant. The NMPC previews them over its horizon. The end-effector references
(:class:`ToolPath`: :class:`CartesianReference` through positions in space,
:class:`CircleReference` around a circle) move a frame of the arm; their angles are
the rest posture the joints are drawn to.
"""

from __future__ import annotations

import csv
import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np

from toolbox.config_loader import ConfigError, require, resolve_path


class Reference(ABC):
    """Interface of every reference profile (a frozen dataclass in practice).

    Subclasses implement :attr:`n_y`, :meth:`sample`, :meth:`velocity` and
    :meth:`segment_times`; the key :meth:`check` names is ``angles_deg``
    unless :attr:`size_key` says otherwise.
    """

    size_key = "angles_deg"
    #: The frame whose position the reference gives (an end-effector reference), else None.
    frame: str | None = None

    @property
    @abstractmethod
    def n_y(self) -> int:
        """Number of outputs."""

    @abstractmethod
    def sample(self, t) -> np.ndarray:
        """References in rad at times t (T,), shape (T, n_y)."""

    @abstractmethod
    def velocity(self, t) -> np.ndarray:
        """Time derivative of :meth:`sample` at times t (T,), rad/s, shape (T, n_y)."""

    @abstractmethod
    def segment_times(self, duration: float) -> np.ndarray:
        """Start times (s), increasing, of the segments the metrics (chi, RMS and maximum error)
        are given per, in a run of ``duration`` s; the first always starts at 0."""

    def check(self, plant) -> None:
        """ConfigError (key :attr:`size_key`) unless there is one angle per plant output."""
        n_y = len(plant.output_index)
        if self.n_y != n_y:
            labels = ", ".join(plant.output_labels)
            message = f"the plant has {n_y} outputs ({labels}), got {self.n_y} angles"
            raise ConfigError(self.size_key, message)

    def located(self, base_dir: str | Path | None) -> Reference:
        """The reference with relative file names resolved against ``base_dir`` (itself here)."""
        return self


def segment_samples(reference: Reference, duration: float, dt: float) -> np.ndarray:
    """Index of the first sample at or after each segment start, shape (n_segments,)."""
    times = np.asarray(reference.segment_times(duration), float)
    return np.ceil(times / dt - 1e-9).astype(int)


def _times(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, float))


def _check_rows(times, rows, key_times="times", key_rows="angles_deg", noun="angle") -> int:
    """Number of values per row; ConfigError unless the table is rectangular and times
    increase (``noun``: what a value is, for the messages)."""
    require(len(times) >= 1, key_times, "needs at least one time")
    require(
        len(rows) == len(times),
        key_rows,
        f"needs one row per time ({len(times)}), got {len(rows)}",
    )
    n_y = len(rows[0]) if rows else 0
    require(n_y >= 1, key_rows, f"rows need at least one {noun}")
    require(all(len(row) == n_y for row in rows), key_rows, f"every row needs {n_y} {noun}s")
    require(
        all(b > a for a, b in zip(times, times[1:])) and times[0] >= 0,
        key_times,
        f"must be >= 0 and strictly increasing, got {list(times)}",
    )
    return n_y


@dataclass(frozen=True)
class StepReference(Reference):
    """Piecewise-constant reference: ``angles_deg[i]`` from ``times[i]`` on.

    Before the first time the reference is ``initial_deg`` (the rest position).
    The number of outputs is the length of the rows. Its segments are the
    intervals between steps (the paper's chi intervals).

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
        n_y = _check_rows(self.times, self.angles_deg)
        require(
            self.initial_deg is None or len(self.initial_deg) == n_y,
            "initial_deg",
            f"needs {n_y} angles (as the rows of angles_deg), got {list(self.initial_deg or ())}",
        )

    @property
    def n_y(self) -> int:
        return len(self.angles_deg[0])

    def sample(self, t) -> np.ndarray:
        t = _times(t)
        initial = np.zeros(self.n_y) if self.initial_deg is None else self.initial_deg
        table = np.deg2rad(np.vstack([initial, self.angles_deg]))
        index = np.searchsorted(np.asarray(self.times) - 1e-9, t, side="right")
        return table[index]

    def velocity(self, t) -> np.ndarray:
        """Zero (a step has no finite derivative; the NMPC tracks no velocity through it)."""
        return np.zeros((_times(t).size, self.n_y))

    def segment_times(self, duration: float) -> np.ndarray:
        """The step times."""
        return np.asarray(self.times, float)

    def step_samples(self, dt: float) -> np.ndarray:
        """Index of the first sample at or after each step time, shape (n_steps,)."""
        return np.ceil(np.asarray(self.times) / dt - 1e-9).astype(int)


def waypoint_path(times, rows, profile: str, t) -> tuple[np.ndarray, np.ndarray]:
    """A path through waypoints and its velocity at times t (T,).

    ``rows[i]`` is reached at ``times[i]``; the first row is held before ``times[0]``, the
    last after ``times[-1]``. In between the path is ``min_jerk`` (the quintic ``10 s^3 -
    15 s^4 + 6 s^5`` of the normalized time ``s``) or ``linear``.

    Parameters
    ----------
    times : sequence of float
        Waypoint times, s, strictly increasing.
    rows : array_like (n_waypoints, m)
        Waypoints, any unit.
    profile : {"min_jerk", "linear"}
    t : array_like (T,)
        Times, s.

    Returns
    -------
    values, velocities : ndarray (T, m)
        The path and its time derivative (unit / s): exactly zero outside the waypoints'
        span, right-continuous at the waypoints of a ``linear`` path.
    """
    times, table, t = np.asarray(times, float), np.asarray(rows, float), _times(t)
    if times.size == 1:
        return np.repeat(table, t.size, axis=0), np.zeros((t.size, table.shape[1]))
    index = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    length = (times[index + 1] - times[index])[:, None]
    s = np.clip((t - times[index])[:, None] / length, 0.0, 1.0)
    if profile == "linear":
        shape, slope = s, np.ones_like(s)
    else:
        shape, slope = s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2
    step = table[index + 1] - table[index]
    inside = ((t >= times[0]) & (t < times[-1]))[:, None]
    return table[index] + shape * step, np.where(inside, slope / length * step, 0.0)


@dataclass(frozen=True)
class WaypointReference(Reference):
    """A trajectory through waypoints: ``angles_deg[i]`` at ``times[i]``, the last one held.

    Before ``times[0]`` the first row is held. Between waypoints the angles
    follow a minimum-jerk profile (the quintic ``10 s^3 - 15 s^4 + 6 s^5`` of the
    normalized time ``s``: zero velocity and acceleration at every waypoint) or
    a straight line at constant velocity (``linear``). Its segments are the
    intervals between waypoints.

    Attributes
    ----------
    times : tuple of float
        Waypoint times, s, strictly increasing, >= 0.
    angles_deg : tuple of tuple of float
        One row of output angles (deg) per waypoint.
    profile : {"min_jerk", "linear"}
        Shape of the motion between waypoints.
    """

    times: tuple[float, ...] = (1.0, 4.0, 8.0, 12.0)
    angles_deg: tuple[tuple[float, ...], ...] = (
        (0.0, 0.0),
        (40.0, -30.0),
        (-20.0, 30.0),
        (30.0, -20.0),
    )
    profile: Literal["min_jerk", "linear"] = "min_jerk"

    def __post_init__(self):
        _check_rows(self.times, self.angles_deg)
        require(
            self.profile in ("min_jerk", "linear"),
            "profile",
            f"expected min_jerk or linear, got {self.profile!r}",
        )

    @property
    def n_y(self) -> int:
        return len(self.angles_deg[0])

    def sample(self, t) -> np.ndarray:
        return waypoint_path(self.times, np.deg2rad(self.angles_deg), self.profile, t)[0]

    def velocity(self, t) -> np.ndarray:
        """Exactly zero at and outside the waypoints' span for ``min_jerk``; the segment's
        slope inside it for ``linear`` (right-continuous, zero before the first time)."""
        return waypoint_path(self.times, np.deg2rad(self.angles_deg), self.profile, t)[1]

    def segment_times(self, duration: float) -> np.ndarray:
        """The waypoint times."""
        return np.asarray(self.times, float)


@dataclass(frozen=True)
class SineReference(Reference):
    """``offset_deg + amplitude_deg sin(2 pi frequency_hz t + phase_deg)`` per output.

    Its segments are the periods of the slowest non-zero frequency (one
    segment if every frequency is zero).

    Attributes
    ----------
    amplitude_deg, frequency_hz, offset_deg, phase_deg : tuple of float
        One value per output: deg, Hz (>= 0), deg, deg.
    """

    amplitude_deg: tuple[float, ...] = (30.0, 20.0)
    frequency_hz: tuple[float, ...] = (0.1, 0.2)
    offset_deg: tuple[float, ...] = (0.0, 0.0)
    phase_deg: tuple[float, ...] = (0.0, 0.0)

    size_key = "amplitude_deg"

    def __post_init__(self):
        n_y = len(self.amplitude_deg)
        require(n_y >= 1, "amplitude_deg", "needs at least one output")
        for key in ("frequency_hz", "offset_deg", "phase_deg"):
            values = getattr(self, key)
            require(
                len(values) == n_y,
                key,
                f"needs {n_y} values (as amplitude_deg), got {len(values)}",
            )
        require(
            all(f >= 0 for f in self.frequency_hz),
            "frequency_hz",
            f"must be >= 0 Hz, got {list(self.frequency_hz)}",
        )

    @property
    def n_y(self) -> int:
        return len(self.amplitude_deg)

    def _angle(self, t):
        omega = 2 * np.pi * np.asarray(self.frequency_hz, float)
        return omega, _times(t)[:, None] * omega + np.deg2rad(self.phase_deg)

    def sample(self, t) -> np.ndarray:
        _, angle = self._angle(t)
        return np.deg2rad(self.offset_deg) + np.deg2rad(self.amplitude_deg) * np.sin(angle)

    def velocity(self, t) -> np.ndarray:
        omega, angle = self._angle(t)
        return np.deg2rad(self.amplitude_deg) * omega * np.cos(angle)

    def segment_times(self, duration: float) -> np.ndarray:
        """Multiples of the slowest period below ``duration``."""
        slowest = min((f for f in self.frequency_hz if f > 0), default=0.0)
        if slowest == 0.0:
            return np.zeros(1)
        return np.arange(0.0, duration - 1e-9, 1.0 / slowest)


@dataclass(frozen=True)
class CsvReference(Reference):
    """A recorded path: a CSV file with a header row, then ``t`` (s) and one angle (deg) per output.

    Angles are interpolated linearly in time; before the first time the first
    row is held, after the last the last. The velocity is the slope of the
    row interval (right-continuous; zero outside the file's span). The whole
    run is one scoring segment.

    Attributes
    ----------
    file : str
        Path of the file, relative to the config file's folder (else to the
        working folder).
    base_dir : str or None
        Folder relative names resolve against (set by the config; not a key).
    """

    file: str = ""
    base_dir: str | None = field(default=None, compare=False, metadata={"config": False})

    size_key = "file"

    def __post_init__(self):
        require(bool(self.file), "file", "needs the path of a CSV file")

    def located(self, base_dir: str | Path | None) -> CsvReference:
        """A copy whose file resolves against ``base_dir``, read now (errors at ``file``)."""
        located = dataclasses.replace(self, base_dir=None if base_dir is None else str(base_dir))
        located.table  # noqa: B018 - read and checked here, where the error names the key
        return located

    @property
    def path(self) -> Path:
        """The resolved file."""
        return resolve_path(self.file, self.base_dir)

    @cached_property
    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (n,), s, and angles (n, n_y), rad, read on first use; ConfigError at ``file``
        for a missing file, no data row or angle column, a row with another number of
        columns than the header, a value that is not a number, times that do not increase."""
        path = self.path
        if not path.is_file():
            raise ConfigError("file", f"CSV file not found: {path}")
        with path.open(newline="") as handle:
            rows = [row for row in csv.reader(handle) if row and any(c.strip() for c in row)]
        if len(rows) < 2 or len(rows[0]) < 2:
            raise ConfigError(
                "file",
                f"{path}: needs a header row (t and one column per angle) and at least one "
                "data row",
            )
        n_columns = len(rows[0])
        values = []
        for line, row in enumerate(rows[1:], start=2):
            if len(row) != n_columns:
                raise ConfigError(
                    "file",
                    f"{path}, line {line}: expected {n_columns} columns (as the header "
                    f"{rows[0]}), got {len(row)}",
                )
            try:
                values.append([float(c) for c in row])
            except ValueError:
                raise ConfigError("file", f"{path}, line {line}: not a number in {row}") from None
        data = np.asarray(values)
        times = data[:, 0]
        if not np.all(np.isfinite(data)) or np.any(np.diff(times) <= 0):
            raise ConfigError(
                "file", f"{path}: times (first column) must be finite and strictly increasing"
            )
        return times, np.deg2rad(data[:, 1:])

    @property
    def n_y(self) -> int:
        return self.table[1].shape[1]

    def sample(self, t) -> np.ndarray:
        times, angles = self.table
        t = _times(t)
        return np.column_stack([np.interp(t, times, column) for column in angles.T])

    def velocity(self, t) -> np.ndarray:
        times, angles = self.table
        t = _times(t)
        if times.size == 1:
            return np.zeros((t.size, self.n_y))
        index = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
        slope = np.diff(angles, axis=0) / np.diff(times)[:, None]
        inside = ((t >= times[0]) & (t < times[-1]))[:, None]
        return np.where(inside, slope[index], 0.0)

    def segment_times(self, duration: float) -> np.ndarray:
        """One segment: the whole run."""
        return np.zeros(1)


class ToolPath(Reference):
    """Base of the end-effector references: a path of a frame, and a rest posture.

    The joint-space reference, :meth:`sample`, is the rest posture ``rest_deg`` at all
    times (its velocity zero): what the joint-space regularisation of a redundant arm
    draws the joints to. Subclasses are frozen dataclasses with the fields ``frame``
    (one of the plant's ``frames``) and ``rest_deg`` (deg, one per output, or None: the
    initial posture, set by the assembly through :meth:`at_start`), and define
    :meth:`tool_sample`, :meth:`tool_velocity` and :meth:`segment_times`.
    """

    rest_deg: tuple[float, ...] | None
    orientation_rpy_deg: tuple[float, ...] | None
    size_key = "rest_deg"

    def tool_rotation(self) -> np.ndarray | None:
        """The frame's reference orientation, held throughout: its axes in the world frame
        as columns, (3, 3), from ``orientation_rpy_deg`` (roll, pitch, yaw about the
        world's x, y and z, in that order: ``R = Rz(yaw) Ry(pitch) Rx(roll)``); None
        when the reference leaves the orientation free."""
        if self.orientation_rpy_deg is None:
            return None
        (cr, cp, cy), (sr, sp, sy) = (
            f(np.deg2rad(self.orientation_rpy_deg)) for f in (np.cos, np.sin)
        )
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        return rz @ ry @ rx

    def _check_rest(self) -> None:
        require(bool(self.frame), "frame", "needs the name of a frame of the plant")
        require(
            self.orientation_rpy_deg is None
            or (len(self.orientation_rpy_deg) == 3 and all(np.isfinite(self.orientation_rpy_deg))),
            "orientation_rpy_deg",
            f"needs 3 finite angles (roll, pitch, yaw in deg), got {self.orientation_rpy_deg}",
        )
        require(
            self.rest_deg is None or (len(self.rest_deg) >= 1 and all(np.isfinite(self.rest_deg))),
            "rest_deg",
            f"needs one finite angle (deg) per output, got {self.rest_deg}",
        )

    def with_rest(self, q0_rad) -> ToolPath:
        """A copy whose ``rest_deg`` is ``q0_rad`` (n_y,), rad, if it has none; itself if it
        has one (a rest posture given in the config stays)."""
        if self.rest_deg is not None:
            return self
        rest = np.rad2deg(np.asarray(q0_rad, float).ravel())
        return dataclasses.replace(self, rest_deg=tuple(float(a) for a in rest))

    def at_start(self, q0_rad, position0_m) -> ToolPath:
        """The reference of a run that starts at the angles ``q0_rad`` (n_y,), rad, with
        the frame at ``position0_m`` (3,), m: :meth:`with_rest`; a path placed relative
        to its start is placed there."""
        return self.with_rest(q0_rad)

    @property
    def n_y(self) -> int:
        return len(self._rest())

    def _rest(self) -> tuple[float, ...]:
        if self.rest_deg is None:
            raise ValueError(
                f"{type(self).__name__}: no rest posture yet (rest_deg: None means the "
                "initial posture, which with_rest(q0) sets before the run)"
            )
        return self.rest_deg

    def sample(self, t) -> np.ndarray:
        """The rest posture, rad, shape (T, n_y)."""
        return np.tile(np.deg2rad(self._rest()), (_times(t).size, 1))

    def velocity(self, t) -> np.ndarray:
        """Zeros, rad/s, shape (T, n_y)."""
        return np.zeros((_times(t).size, len(self._rest())))

    @abstractmethod
    def tool_sample(self, t) -> np.ndarray:
        """Positions of the frame, m, at times t (T,), shape (T, 3)."""

    @abstractmethod
    def tool_velocity(self, t) -> np.ndarray:
        """Velocities of the frame, m/s, at times t (T,), shape (T, 3)."""

    def check(self, plant) -> None:
        """ConfigError at ``frame`` unless the plant knows the frame, at ``rest_deg`` unless
        it has one angle per plant output."""
        plant.frame_position(self.frame)
        if self.rest_deg is not None:
            super().check(plant)


@dataclass(frozen=True)
class CartesianReference(ToolPath):
    """A frame of the arm moved through positions: ``positions_m[i]`` at ``times[i]``.

    The path between positions is that of :class:`WaypointReference` (``min_jerk`` or
    ``linear``, the first position held before ``times[0]``, the last after the last
    time): :meth:`tool_sample` and :meth:`tool_velocity`, in the world frame of the
    plant's dynamics (:meth:`toolbox.models.Plant.frame_position`). The joint-space
    reference is the rest posture (:class:`ToolPath`). Its segments are the intervals
    between positions.

    Attributes
    ----------
    frame : str
        The frame that follows the path, one of the plant's ``frames`` (a link of a URDF
        arm; ``elbow`` or ``tip`` of the 2-DOF arm).
    positions_m : tuple of tuple of float
        One position (x, y, z), m, per time.
    times : tuple of float
        Times, s, strictly increasing, >= 0.
    profile : {"min_jerk", "linear"}
        Shape of the motion between positions.
    rest_deg : tuple of float or None
        Rest posture, deg, one angle per plant output; None: the initial posture (set by
        the assembly through :meth:`with_rest`).
    orientation_rpy_deg : tuple of float or None
        The frame's orientation, held throughout: roll, pitch and yaw, deg, about the
        world's x, y and z (:meth:`ToolPath.tool_rotation`); None: free.
    """

    frame: str = "tip"
    positions_m: tuple[tuple[float, ...], ...] = ((0.3, 0.0, -0.45), (0.45, 0.0, -0.2))
    times: tuple[float, ...] = (0.5, 2.0)
    profile: Literal["min_jerk", "linear"] = "min_jerk"
    rest_deg: tuple[float, ...] | None = None
    orientation_rpy_deg: tuple[float, ...] | None = None

    def __post_init__(self):
        for i, row in enumerate(self.positions_m):
            require(
                len(row) == 3 and all(np.isfinite(row)),
                f"positions_m[{i}]",
                f"needs 3 finite coordinates (x, y, z in m), got {list(row)}",
            )
        _check_rows(self.times, self.positions_m, key_rows="positions_m", noun="coordinate")
        require(
            self.profile in ("min_jerk", "linear"),
            "profile",
            f"expected min_jerk or linear, got {self.profile!r}",
        )
        self._check_rest()

    def tool_sample(self, t) -> np.ndarray:
        return waypoint_path(self.times, self.positions_m, self.profile, t)[0]

    def tool_velocity(self, t) -> np.ndarray:
        """As :meth:`WaypointReference.velocity`, m/s, shape (T, 3)."""
        return waypoint_path(self.times, self.positions_m, self.profile, t)[1]

    def segment_times(self, duration: float) -> np.ndarray:
        """The times of the positions."""
        return np.asarray(self.times, float)


_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


@dataclass(frozen=True)
class CircleReference(ToolPath):
    """A frame of the arm driven around a circle in a plane of the world frame.

    The frame holds its start point until ``start_time``, goes ``turns`` times around
    in ``turns * period_s`` s, and holds the start point again. Its angle on the circle
    is ``phase_deg`` at the start and grows from the plane's first axis toward its
    second (counter-clockwise seen from the positive third axis); with ``min_jerk`` it
    starts and ends at rest (peak speed 1.875 times the mean), with ``constant`` it
    moves at the mean speed throughout (a velocity step at both ends).

    Attributes
    ----------
    frame : str
        The frame that follows the circle, one of the plant's ``frames``.
    radius_m : float
        Radius, m, > 0.
    period_s : float
        Time of one turn, s, > 0.
    start_time : float
        Time the motion starts, s, >= 0.
    turns : float
        Turns, > 0.
    phase_deg : float
        Angle of the start point on the circle, deg.
    plane : {"xy", "xz", "yz"}
        The plane of the circle, spanned by two axes of the world frame.
    center_m : tuple of float or None
        Centre (x, y, z), m. None: the circle through the frame's initial position at
        ``phase_deg`` (set by the assembly, :meth:`at_start`), so that the frame starts on it.
    profile : {"min_jerk", "constant"}
        How the angle grows over the turns.
    rest_deg : tuple of float or None
        Rest posture, deg, as :class:`CartesianReference`'s.
    orientation_rpy_deg : tuple of float or None
        The frame's orientation, held throughout, as :class:`CartesianReference`'s.
    """

    frame: str = "tip"
    radius_m: float = 0.1
    period_s: float = 4.0
    start_time: float = 0.5
    turns: float = 1.0
    phase_deg: float = 0.0
    plane: Literal["xy", "xz", "yz"] = "xy"
    center_m: tuple[float, ...] | None = None
    profile: Literal["min_jerk", "constant"] = "min_jerk"
    rest_deg: tuple[float, ...] | None = None
    orientation_rpy_deg: tuple[float, ...] | None = None

    def __post_init__(self):
        for key in ("radius_m", "period_s", "turns"):
            value = getattr(self, key)
            require(np.isfinite(value) and value > 0, key, f"must be > 0, got {value}")
        require(
            np.isfinite(self.start_time) and self.start_time >= 0,
            "start_time",
            f"must be >= 0 s, got {self.start_time}",
        )
        require(np.isfinite(self.phase_deg), "phase_deg", f"must be finite, got {self.phase_deg}")
        require(self.plane in _PLANES, "plane", f"expected xy, xz or yz, got {self.plane!r}")
        require(
            self.center_m is None or (len(self.center_m) == 3 and all(np.isfinite(self.center_m))),
            "center_m",
            f"needs 3 finite coordinates (x, y, z in m), got {self.center_m}",
        )
        require(
            self.profile in ("min_jerk", "constant"),
            "profile",
            f"expected min_jerk or constant, got {self.profile!r}",
        )
        self._check_rest()

    def at_start(self, q0_rad, position0_m) -> CircleReference:
        """With the rest posture (:meth:`ToolPath.with_rest`) and, without ``center_m``, the
        centre that puts ``position0_m`` (3,), m, on the circle at ``phase_deg``."""
        reference = self.with_rest(q0_rad)
        if self.center_m is not None:
            return reference
        e1, e2 = self._axes()
        phase = np.deg2rad(self.phase_deg)
        center = np.asarray(position0_m, float) - self.radius_m * (
            np.cos(phase) * e1 + np.sin(phase) * e2
        )
        return dataclasses.replace(reference, center_m=tuple(float(c) for c in center))

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        first, second = _PLANES[self.plane]
        return np.eye(3)[first], np.eye(3)[second]

    def _angle(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Angle on the circle, rad, and its rate, rad/s, at times t (T,)."""
        t, duration = _times(t), self.turns * self.period_s
        s = np.clip((t - self.start_time) / duration, 0.0, 1.0)
        moving = (t > self.start_time) & (t < self.start_time + duration)
        if self.profile == "min_jerk":
            shape, rate = 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4
        else:
            shape, rate = s, np.ones_like(s)
        sweep = 2 * np.pi * self.turns
        return np.deg2rad(self.phase_deg) + sweep * shape, np.where(
            moving, sweep * rate / duration, 0
        )

    def _center(self) -> np.ndarray:
        if self.center_m is None:
            raise ValueError(
                "circle reference: no centre yet (center_m: None means the circle through "
                "the frame's initial position, which at_start sets before the run)"
            )
        return np.asarray(self.center_m, float)

    def tool_sample(self, t) -> np.ndarray:
        angle, _ = self._angle(t)
        e1, e2 = self._axes()
        offset = np.outer(np.cos(angle), e1) + np.outer(np.sin(angle), e2)
        return self._center() + self.radius_m * offset

    def tool_velocity(self, t) -> np.ndarray:
        angle, rate = self._angle(t)
        e1, e2 = self._axes()
        direction = np.outer(-np.sin(angle), e1) + np.outer(np.cos(angle), e2)
        return self.radius_m * rate[:, None] * direction

    def segment_times(self, duration: float) -> np.ndarray:
        """Before the motion, the motion, after it (those that start within the run)."""
        end = self.start_time + self.turns * self.period_s
        times = [0.0] + [t for t in (self.start_time, end) if 0 < t < duration]
        return np.asarray(sorted(set(times)), float)


def tool_signals(reference, plant, time, states) -> dict[str, np.ndarray]:
    """The end-effector signals of a run, as the :class:`~toolbox.result.Result` keeps
    them; empty for a run whose reference is not an end-effector one (:class:`ToolPath`).

    Parameters
    ----------
    reference : Reference
        The run's reference.
    plant : toolbox.models.Plant
        The plant, for the forward kinematics of ``reference.frame``.
    time : ndarray (n + 1,)
        Sample times, s.
    states : ndarray (n + 1, n_x)
        The plant's states; their outputs are the joint angles, rad.

    Returns
    -------
    dict
        ``tool_references`` and ``tool_positions`` (n + 1, 3): the reference position and
        the frame's position at each sample, m; with a reference orientation also
        ``tool_orientation_errors`` (n + 1,): the angle between the frame's orientation
        and the reference's, deg.
    """
    if not isinstance(reference, ToolPath):
        return {}
    n = len(states)
    angles = np.asarray(states, float)[:, list(plant.output_index)]
    positions, rotations = plant.frame_pose(reference.frame).map(n)(angles.T)
    out = {
        "tool_references": reference.tool_sample(np.asarray(time, float)),
        "tool_positions": np.asarray(positions).T,
    }
    target = reference.tool_rotation()
    if target is not None:
        rotations = np.asarray(rotations).reshape(3, n, 3)  # [R_0 R_1 ...], R_k[i, j]
        cosine = (np.einsum("ij,ikj->k", target, rotations) - 1) / 2
        out["tool_orientation_errors"] = np.rad2deg(np.arccos(np.clip(cosine, -1, 1)))
    return out
