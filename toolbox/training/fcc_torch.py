"""The FCC network in PyTorch (float64), with the same weight layout as the JSON file.

Only training imports this module; :class:`toolbox.predictors.FCCPredictor`
evaluates the exported network without torch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from toolbox.predictors.fcc import OUTPUT_FORMS, FCCPredictor


class FCCNet(nn.Module):
    """Fully connected cascade: ``x_next = f(x, tau)`` with ``tau = p * u``.

    Hidden neuron ``k`` (tanh) sees a bias, all ``n_inputs`` scaled inputs and
    hidden neurons ``0 .. k-1``; each output neuron sees a bias, all inputs and
    all hidden neurons. Input and output scaling are buffers of the module.

    Parameters
    ----------
    n_x, n_u : int
        State and input sizes; the network has ``n_x + n_u`` inputs and ``n_x`` outputs.
    n_hidden : int
        Hidden neurons.
    output_activation : {"linear", "tanh"}
    output_form : {"increment", "state", "trapezoid"}
        Predict ``x_next - x``, ``x_next``, or (trapezoid) the rate increments and
        the angles' deviation from trapezoidal integration of the rates.
    generator : torch.Generator, optional
        Source of the random initial weights.
    dt : float, optional
        Sampling period in s; required by the trapezoid form.
    """

    def __init__(
        self,
        n_x: int,
        n_u: int,
        n_hidden: int = 12,
        output_activation: str = "linear",
        output_form: str = "increment",
        generator: torch.Generator | None = None,
        dt: float | None = None,
    ):
        super().__init__()
        if output_activation not in ("linear", "tanh"):
            raise ValueError(
                f"output_activation must be 'linear' or 'tanh', got {output_activation!r}"
            )
        if output_form not in OUTPUT_FORMS:
            raise ValueError(f"output_form must be one of {OUTPUT_FORMS}, got {output_form!r}")
        if output_form == "trapezoid" and (n_x % 2 or dt is None):
            raise ValueError("output_form 'trapezoid' needs an even n_x (angles, rates) and dt")
        self.dt = None if dt is None else float(dt)
        self.n_x, self.n_u, self.n_hidden = int(n_x), int(n_u), int(n_hidden)
        self.output_activation = output_activation
        self.output_form = output_form
        n_in = self.n_inputs
        opts = {"dtype": torch.float64}
        self.hidden = nn.ParameterList(
            [
                nn.Parameter(
                    torch.randn(1 + n_in + k, generator=generator, **opts) / np.sqrt(1 + n_in + k)
                )
                for k in range(self.n_hidden)
            ]
        )
        self.output = nn.Parameter(torch.zeros(self.n_x, 1 + n_in + self.n_hidden, **opts))
        self.register_buffer("input_offset", torch.zeros(n_in, **opts))
        self.register_buffer("input_scale", torch.ones(n_in, **opts))
        self.register_buffer("output_offset", torch.zeros(self.n_x, **opts))
        self.register_buffer("output_scale", torch.ones(self.n_x, **opts))

    @property
    def n_inputs(self) -> int:
        return self.n_x + self.n_u

    @property
    def n_weights(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def features(self, x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """Bias, scaled inputs and hidden activations, shape (n, 1 + n_inputs + n_hidden)."""
        z = (torch.cat([x, tau], dim=-1) - self.input_offset) / self.input_scale
        a = torch.cat([torch.ones_like(z[..., :1]), z], dim=-1)
        for w in self.hidden:
            a = torch.cat([a, torch.tanh(a @ w).unsqueeze(-1)], dim=-1)
        return a

    def scaled_output(self, x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """Network output before the output scaling, shape (n, n_x)."""
        y = self.features(x, tau) @ self.output.T
        return torch.tanh(y) if self.output_activation == "tanh" else y

    def forward(self, x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """Next state, shape (n, n_x), from x (n, n_x) and the effective torque tau (n, n_u)."""
        out = self.output_offset + self.output_scale * self.scaled_output(x, tau)
        if self.output_form == "state":
            return out
        if self.output_form == "increment":
            return x + out
        n = self.n_x // 2
        rates = x[..., n:] + out[..., n:]
        angles = x[..., :n] + self.dt / 2 * (x[..., n:] + rates) + out[..., :n]
        return torch.cat([angles, rates], dim=-1)

    def raw_target(self, x, x_next):
        """Unscaled output targets for samples (x, x_next) (arrays or tensors)."""
        if self.output_form == "state":
            return x_next
        if self.output_form == "increment":
            return x_next - x
        n = self.n_x // 2
        q, dq, q1, dq1 = x[..., :n], x[..., n:], x_next[..., :n], x_next[..., n:]
        return torch.cat([q1 - q - self.dt / 2 * (dq + dq1), dq1 - dq], dim=-1)

    def target(self, x: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
        """Scaled training target of :meth:`scaled_output` for samples (x, x_next)."""
        return (self.raw_target(x, x_next) - self.output_offset) / self.output_scale

    def set_scaling(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """Offsets and scales from data: mean and standard deviation per column."""
        for name, data in (("input", inputs), ("output", outputs)):
            mean, std = np.mean(data, axis=0), np.std(data, axis=0)
            getattr(self, f"{name}_offset").copy_(torch.as_tensor(mean))
            getattr(self, f"{name}_scale").copy_(torch.as_tensor(np.where(std > 0, std, 1.0)))

    def to_predictor(
        self,
        dt: float,
        state_labels: Sequence[str],
        input_labels: Sequence[str],
        metadata: dict | None = None,
    ) -> FCCPredictor:
        """The same network as a torch-free CasADi/numpy :class:`FCCPredictor`."""
        to_np = lambda t: t.detach().cpu().numpy().astype(float)  # noqa: E731
        return FCCPredictor(
            hidden=[to_np(w) for w in self.hidden],
            output=to_np(self.output),
            input_offset=to_np(self.input_offset),
            input_scale=to_np(self.input_scale),
            output_offset=to_np(self.output_offset),
            output_scale=to_np(self.output_scale),
            dt=dt,
            state_labels=state_labels,
            input_labels=input_labels,
            output_activation=self.output_activation,
            output_form=self.output_form,
            metadata=metadata,
        )

    @classmethod
    def from_predictor(cls, predictor: FCCPredictor) -> FCCNet:
        """A torch copy of an exported network (for fine-tuning or checks)."""
        net = cls(
            predictor.n_x,
            predictor.n_u,
            predictor.n_hidden,
            predictor.output_activation,
            predictor.output_form,
            dt=predictor.dt,
        )
        with torch.no_grad():
            for w, v in zip(net.hidden, predictor.hidden):
                w.copy_(torch.as_tensor(v))
            net.output.copy_(torch.as_tensor(predictor.output))
            for name in ("input_offset", "input_scale", "output_offset", "output_scale"):
                getattr(net, name).copy_(torch.as_tensor(getattr(predictor, name)))
        return net
