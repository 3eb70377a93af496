"""Fully connected cascade (FCC) neural network predictor, loaded from plain JSON.

The network maps the scaled inputs ``(x, p * u)`` to the scaled state increment
``x_next - x`` (``increment``), to ``x_next`` (``state``), or, for mechanical
states ``x = [q, dq]``, to the rate increment ``dq' - dq`` and the angles'
deviation from trapezoidal integration ``q' - q - dt/2 (dq + dq')``
(``trapezoid``; then ``dq' = dq + out_rate`` and ``q' = q + dt/2 (dq + dq') + out_angle``).
Hidden neuron ``k`` sees a bias, all inputs and hidden neurons ``0 .. k-1``;
every output neuron sees a bias, all inputs and all hidden neurons. This module
needs only numpy and CasADi; training lives in :mod:`toolbox.training` (PyTorch).

File format (``format: "ftnmpc-fcc"``, ``version: 1``)::

    {"format": "ftnmpc-fcc", "version": 1,
     "topology": {"n_inputs": 6, "n_hidden": 12, "n_outputs": 4,
                  "hidden_activation": "tanh", "output_activation": "linear"},
     "output_form": "increment",
     "weights": {"hidden": [[b, w_in..., w_prev_hidden...], ...],   # k-th: 1 + n_in + k
                 "output": [[b, w_in..., w_hidden...], ...]},       # each: 1 + n_in + n_hidden
     "scaling": {"input_offset": [...], "input_scale": [...],        # n_inputs each
                 "output_offset": [...], "output_scale": [...]},     # n_outputs each
     "dt": 0.015, "state_labels": [...], "input_labels": [...],
     "metadata": {...}}                                             # free-form, optional

Scaled input ``z = (input - input_offset) / input_scale``; network output ``y``;
prediction ``output_offset + output_scale * y``.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from toolbox.io import atomic_write
from toolbox.predictors.base import Predictor

FORMAT = "ftnmpc-fcc"
VERSION = 1
ACTIVATIONS = ("linear", "tanh")
OUTPUT_FORMS = ("increment", "state", "trapezoid")
#: Shipped networks (``toolbox/data``) by name: the paper's arm, the upright 3-DOF URDF arm,
#: and the UR5 of example-robot-data.
PRETRAINED = {"arm": "fcc_arm.json", "arm3dof": "fcc_arm3dof.json", "ur5": "fcc_ur5.json"}


class FCCPredictor(Predictor):
    """FCC network as a discrete-time predictor ``x_next = f(x, u, p)``.

    Build it with :meth:`load`, :meth:`from_dict` or :meth:`pretrained`; the
    constructor takes already-checked numpy arrays.

    Parameters
    ----------
    hidden : list of ndarray
        ``hidden[k]`` has shape ``(1 + n_inputs + k,)``: bias, input weights,
        weights of earlier hidden neurons.
    output : ndarray, shape (n_outputs, 1 + n_inputs + n_hidden)
    input_offset, input_scale : ndarray, shape (n_inputs,)
    output_offset, output_scale : ndarray, shape (n_outputs,)
    dt : float
        Sampling period in s the network was trained for.
    state_labels, input_labels : sequence of str
    output_activation : {"linear", "tanh"}
    output_form : {"increment", "state"}
    metadata : dict, optional
        Free-form training information, kept on round trips.
    """

    def __init__(
        self,
        hidden,
        output,
        input_offset,
        input_scale,
        output_offset,
        output_scale,
        dt: float,
        state_labels,
        input_labels,
        output_activation: str = "linear",
        output_form: str = "increment",
        metadata: dict | None = None,
    ):
        self.state_labels = tuple(state_labels)
        self.input_labels = tuple(input_labels)
        self.hidden = [np.asarray(w, float) for w in hidden]
        self.output = np.asarray(output, float)
        self.input_offset = np.asarray(input_offset, float)
        self.input_scale = np.asarray(input_scale, float)
        self.output_offset = np.asarray(output_offset, float)
        self.output_scale = np.asarray(output_scale, float)
        self.output_activation = output_activation
        self.output_form = output_form
        self.metadata = dict(metadata or {})
        _check_arrays(self, "FCCPredictor")
        super().__init__(dt)

    # -- topology ---------------------------------------------------------------------------

    @property
    def n_inputs(self) -> int:
        return self.n_x + self.n_u

    @property
    def n_hidden(self) -> int:
        return len(self.hidden)

    @property
    def n_outputs(self) -> int:
        return self.n_x

    @property
    def n_weights(self) -> int:
        """Number of trainable weights, biases included."""
        return sum(w.size for w in self.hidden) + self.output.size

    # -- evaluation -------------------------------------------------------------------------

    def expression(self, x, u, p):
        z = (ca.vertcat(x, p * u) - self.input_offset) / self.input_scale
        acts = [ca.SX(1.0), z]
        for w in self.hidden:
            a = ca.vertcat(*acts)
            acts.append(ca.tanh(ca.dot(ca.DM(w), a)))
        a = ca.vertcat(*acts)
        y = ca.mtimes(ca.DM(self.output), a)
        if self.output_activation == "tanh":
            y = ca.tanh(y)
        return self._combine(x, self.output_offset + self.output_scale * y, ca.vertcat)

    def _combine(self, x, out, cat):
        if self.output_form == "state":
            return out
        if self.output_form == "increment":
            return x + out
        n = self.n_x // 2
        rates = x[n:] + out[n:]
        return cat(x[:n] + self.dt / 2 * (x[n:] + rates) + out[:n], rates)

    def step_many(self, x, u, p=None) -> np.ndarray:
        """Vectorized numpy step: x (n, n_x), u (n, n_u), p (n_p,) or (n, n_p) -> (n, n_x)."""
        x = np.atleast_2d(np.asarray(x, float))
        u = np.atleast_2d(np.asarray(u, float))
        p = self.default_params() if p is None else np.asarray(p, float)
        if x.shape[1] != self.n_x or u.shape[1] != self.n_u or x.shape[0] != u.shape[0]:
            raise ValueError(
                f"expected x (n, {self.n_x}) and u (n, {self.n_u}); got {x.shape}, {u.shape}"
            )
        z = (np.hstack([x, p * u]) - self.input_offset) / self.input_scale
        a = np.hstack([np.ones((len(x), 1)), z])
        for w in self.hidden:
            a = np.hstack([a, np.tanh(a @ w)[:, None]])
        y = a @ self.output.T
        if self.output_activation == "tanh":
            y = np.tanh(y)
        out = self.output_offset + self.output_scale * y
        combined = self._combine(x.T, out.T, lambda a, b: np.concatenate([a, b]))
        return combined.T

    # -- (de)serialization ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain data of the JSON file format (see the module docstring)."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "topology": {
                "n_inputs": self.n_inputs,
                "n_hidden": self.n_hidden,
                "n_outputs": self.n_outputs,
                "hidden_activation": "tanh",
                "output_activation": self.output_activation,
            },
            "output_form": self.output_form,
            "weights": {
                "hidden": [w.tolist() for w in self.hidden],
                "output": self.output.tolist(),
            },
            "scaling": {
                "input_offset": self.input_offset.tolist(),
                "input_scale": self.input_scale.tolist(),
                "output_offset": self.output_offset.tolist(),
                "output_scale": self.output_scale.tolist(),
            },
            "dt": self.dt,
            "state_labels": list(self.state_labels),
            "input_labels": list(self.input_labels),
            "metadata": self.metadata,
        }

    def save(self, path: str | Path) -> Path:
        """Write the plain JSON file atomically; return its path."""
        path = Path(path)
        text = json.dumps(self.to_dict(), indent=1) + "\n"
        atomic_write(path, lambda f: f.write(text.encode()))
        return path

    @classmethod
    def from_dict(cls, data: Any, dt: float | None = None, source: str = "<dict>") -> FCCPredictor:
        """Build from the plain data of the file format.

        Parameters
        ----------
        data : dict
        dt : float, optional
            If given, the file's ``dt`` must equal it (to 1e-12 s).
        source : str
            Name used in error messages (the file path when loading).

        Raises
        ------
        ValueError
            Naming ``source`` and what is wrong: missing key, wrong format or
            version, wrong weight shape, non-finite number, dt mismatch.
        """

        def fail(message: str):
            raise ValueError(f"{source}: {message}")

        if not isinstance(data, dict):
            fail(f"expected a JSON object, got {type(data).__name__}")
        fmt = _get(data, "format", source)
        if fmt != FORMAT:
            fail(f"format must be {FORMAT!r}, got {fmt!r}")
        version = _get(data, "version", source)
        if version != VERSION:
            fail(f"unsupported format version {version!r}; this toolbox reads version {VERSION}")
        topo = _get(data, "topology", source)
        n_in = _int(_get(topo, "n_inputs", source, "topology"), "topology.n_inputs", source)
        n_h = _int(_get(topo, "n_hidden", source, "topology"), "topology.n_hidden", source)
        n_out = _int(_get(topo, "n_outputs", source, "topology"), "topology.n_outputs", source)
        hidden_act = topo.get("hidden_activation", "tanh")
        if hidden_act != "tanh":
            fail(f"topology.hidden_activation must be 'tanh', got {hidden_act!r}")
        out_act = topo.get("output_activation", "linear")
        if out_act not in ACTIVATIONS:
            fail(f"topology.output_activation must be one of {ACTIVATIONS}, got {out_act!r}")
        form = data.get("output_form", "increment")
        if form not in OUTPUT_FORMS:
            fail(f"output_form must be one of {OUTPUT_FORMS}, got {form!r}")
        state_labels = _get(data, "state_labels", source)
        input_labels = _get(data, "input_labels", source)
        for key, labels in (("state_labels", state_labels), ("input_labels", input_labels)):
            if not isinstance(labels, list) or not all(isinstance(s, str) for s in labels):
                fail(f"{key} must be a list of strings")
        if len(state_labels) != n_out:
            fail(f"topology.n_outputs is {n_out} but there are {len(state_labels)} state_labels")
        if len(state_labels) + len(input_labels) != n_in:
            fail(
                f"topology.n_inputs is {n_in} but state_labels + input_labels give "
                f"{len(state_labels) + len(input_labels)}"
            )
        weights = _get(data, "weights", source)
        hidden_raw = _get(weights, "hidden", source, "weights")
        if not isinstance(hidden_raw, list) or len(hidden_raw) != n_h:
            got = len(hidden_raw) if isinstance(hidden_raw, list) else type(hidden_raw).__name__
            fail(f"weights.hidden must list {n_h} neurons (topology.n_hidden), got {got}")
        hidden = [
            _array(w, (1 + n_in + k,), f"weights.hidden[{k}]", source)
            for k, w in enumerate(hidden_raw)
        ]
        output = _array(
            _get(weights, "output", source, "weights"),
            (n_out, 1 + n_in + n_h),
            "weights.output",
            source,
        )
        scaling = _get(data, "scaling", source)
        arrays = {}
        for key, size in (
            ("input_offset", n_in),
            ("input_scale", n_in),
            ("output_offset", n_out),
            ("output_scale", n_out),
        ):
            arrays[key] = _array(
                _get(scaling, key, source, "scaling"), (size,), f"scaling.{key}", source
            )
            if key.endswith("scale") and not np.all(arrays[key] > 0):
                fail(f"scaling.{key} must be > 0, got {arrays[key].tolist()}")
        file_dt = _get(data, "dt", source)
        if isinstance(file_dt, bool) or not isinstance(file_dt, (int, float)) or not file_dt > 0:
            fail(f"dt must be a number > 0 s, got {file_dt!r}")
        if dt is not None and not math.isclose(file_dt, dt, rel_tol=0, abs_tol=1e-12):
            fail(f"dt mismatch: the network was trained for dt = {file_dt} s, required {dt} s")
        metadata = data.get("metadata", {})
        if not isinstance(metadata, dict):
            fail("metadata must be a JSON object")
        return cls(
            hidden,
            output,
            dt=float(file_dt),
            state_labels=state_labels,
            input_labels=input_labels,
            output_activation=out_act,
            output_form=form,
            metadata=metadata,
            **arrays,
        )

    @classmethod
    def load(cls, path: str | Path, dt: float | None = None) -> FCCPredictor:
        """Read a JSON model file; ``ValueError`` naming the file if it is bad."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as err:
            raise ValueError(f"{path}: cannot read FCC model file ({err.strerror})") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from None
        return cls.from_dict(data, dt=dt, source=str(path))

    @classmethod
    def pretrained(cls, name: str = "arm", dt: float | None = None) -> FCCPredictor:
        """A shipped model: ``arm`` (the paper's 2-DOF arm, ``toolbox/data/fcc_arm.json``),
        ``arm3dof`` (``examples/robots/arm3dof.urdf``, ``fcc_arm3dof.json``) or ``ur5``
        (``UrdfArm.from_robot("ur5")``, ``fcc_ur5.json``)."""
        if name not in PRETRAINED:
            raise ValueError(f"no shipped FCC model {name!r}; shipped: {', '.join(PRETRAINED)}")
        with resources.as_file(resources.files("toolbox") / "data" / PRETRAINED[name]) as path:
            return cls.load(path, dt=dt)

    def __repr__(self) -> str:
        return (
            f"FCCPredictor(n_inputs={self.n_inputs}, n_hidden={self.n_hidden}, "
            f"n_outputs={self.n_outputs}, dt={self.dt})"
        )


def _get(mapping: Any, key: str, source: str, parent: str = "") -> Any:
    where = f"{parent}.{key}" if parent else key
    if not isinstance(mapping, dict):
        raise ValueError(f"{source}: {parent or 'file'} must be a JSON object")
    if key not in mapping:
        raise ValueError(f"{source}: missing key {where!r}")
    return mapping[key]


def _int(value: Any, key: str, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{source}: {key} must be an integer >= 0, got {value!r}")
    return value


def _array(value: Any, shape: tuple[int, ...], key: str, source: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: {key} must be numbers with shape {shape}") from None
    if arr.shape != shape:
        raise ValueError(f"{source}: {key} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{source}: {key} contains non-finite numbers")
    return arr


def _check_arrays(net: FCCPredictor, source: str) -> None:
    n_in, n_h, n_out = net.n_x + net.n_u, len(net.hidden), net.n_x
    for k, w in enumerate(net.hidden):
        if w.shape != (1 + n_in + k,):
            raise ValueError(
                f"{source}: hidden[{k}] has shape {w.shape}, expected {(1 + n_in + k,)}"
            )
    if net.output.shape != (n_out, 1 + n_in + n_h):
        raise ValueError(
            f"{source}: output has shape {net.output.shape}, expected {(n_out, 1 + n_in + n_h)}"
        )
    for name, size in (("input_offset", n_in), ("input_scale", n_in)):
        if getattr(net, name).shape != (size,):
            raise ValueError(f"{source}: {name} must have shape ({size},)")
    for name in ("output_offset", "output_scale"):
        if getattr(net, name).shape != (n_out,):
            raise ValueError(f"{source}: {name} must have shape ({n_out},)")
    if net.output_activation not in ACTIVATIONS:
        raise ValueError(f"{source}: output_activation must be one of {ACTIVATIONS}")
    if net.output_form not in OUTPUT_FORMS:
        raise ValueError(f"{source}: output_form must be one of {OUTPUT_FORMS}")
    if net.output_form == "trapezoid" and net.n_x % 2:
        raise ValueError(f"{source}: output_form 'trapezoid' needs an even number of states")
