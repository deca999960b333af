"""The LSTM inverse model and the controller built on it (torch, no ROS).

The inverse model (the paper's Fig. 3.3) maps the tip angle now and one step later,
(θ_t, θ_{t+1}) [rad], to the pressure u_t [Pa] that moves the finger from one to the other,
with an LSTM carrying the history a single pair cannot show (velocity, the slow modes):

    x_t = ((θ_t, θ_{t+1}) − input_mean) / input_std
    h_t, c_t = LSTM(x_t, (h_{t−1}, c_{t−1}))          L stacked layers of H units
    u_t = output_mean + output_std · (w · h_t^L + b)

``LstmController`` turns it into the controller contract of ``finger_common.controller_node``:

- ``open_loop`` (Fig. 3.4) feeds (θʳ_t, θʳ_{t+1}): the pressure schedule of the reference alone;
- ``closed_loop`` (Fig. 3.5) feeds (θ_t measured, θʳ_{t+1}): the pressure that should bring the
  finger from where it is to where the reference will be.

The (h, c) state is carried from step to step and the output clipped to [0, p_max].
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch
from torch import nn

MODES = ("open_loop", "closed_loop")


class InverseModel(nn.Module):
    """Stacked LSTM (batch_first) plus a linear head, on normalised inputs and output.

    The normalisation lives in non-persistent buffers (``input_mean``, ``input_std``,
    ``output_mean``, ``output_std``): the state dict holds only the learned weights, and the
    model file's JSON holds the normalisation (see ``lstm_controller.io``). ``metadata`` is
    the rest of that JSON (dt, p_max, provenance), a plain dict.
    """

    def __init__(self, hidden_size: int = 32, num_layers: int = 2, input_size: int = 2,
                 input_mean: Sequence[float] = (0.0, 0.0), input_std: Sequence[float] = (1.0, 1.0),
                 output_mean: float = 0.0, output_std: float = 1.0, metadata: dict | None = None):
        super().__init__()
        self.input_size, self.hidden_size, self.num_layers = int(input_size), int(hidden_size), int(num_layers)
        self.lstm = nn.LSTM(self.input_size, self.hidden_size, self.num_layers, batch_first=True)
        self.head = nn.Linear(self.hidden_size, 1)
        self.register_buffer("input_mean", torch.zeros(self.input_size), persistent=False)
        self.register_buffer("input_std", torch.ones(self.input_size), persistent=False)
        self.register_buffer("output_mean", torch.zeros(()), persistent=False)
        self.register_buffer("output_std", torch.ones(()), persistent=False)
        self.set_normalisation(input_mean, input_std, output_mean, output_std)
        self.metadata: dict = dict(metadata or {})

    # ---- normalisation ------------------------------------------------------------------
    def set_normalisation(self, input_mean, input_std, output_mean, output_std) -> None:
        im = torch.as_tensor(input_mean, dtype=torch.float32).reshape(-1)
        isd = torch.as_tensor(input_std, dtype=torch.float32).reshape(-1)
        if im.numel() != self.input_size or isd.numel() != self.input_size:
            raise ValueError(f"normalisation: input mean/std need {self.input_size} values, "
                             f"got {im.numel()} and {isd.numel()}")
        values = torch.cat([im, isd, torch.tensor([float(output_mean), float(output_std)])])
        if not bool(torch.isfinite(values).all()):
            raise ValueError(f"normalisation: values must be finite, got {values.tolist()}")
        if not (bool((isd > 0).all()) and float(output_std) > 0):
            raise ValueError("normalisation: standard deviations must be > 0")
        self.input_mean.copy_(im)
        self.input_std.copy_(isd)
        self.output_mean.fill_(float(output_mean))
        self.output_std.fill_(float(output_std))

    def normalisation(self) -> dict:
        return {"input_mean": [float(v) for v in self.input_mean], "input_std": [float(v) for v in self.input_std],
                "output_mean": float(self.output_mean), "output_std": float(self.output_std)}

    # ---- forward ------------------------------------------------------------------------
    def zero_state(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (self.num_layers, batch, self.hidden_size)
        return torch.zeros(shape), torch.zeros(shape)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None):
        """Normalised inputs (B, T, 2) -> (normalised u (B, T), (h, c))."""
        out, state = self.lstm(x, state)
        return self.head(out).squeeze(-1), state

    def predict(self, theta_pairs: torch.Tensor, state=None):
        """Physical units: (B, T, 2) angle pairs [rad] -> (u [Pa] (B, T), (h, c)), unclipped."""
        y, state = self((theta_pairs - self.input_mean) / self.input_std, state)
        return y * self.output_std + self.output_mean, state


class LstmState(NamedTuple):
    """The controller's memory: the LSTM's hidden and cell states, each (layers, 1, hidden)."""

    h: torch.Tensor
    c: torch.Tensor


class LstmController:
    """An inverse model as a controller: ``initial_state()`` and ``act(state, θ, preview)``.

    ``act`` never modifies the state it is given (it returns new tensors), so replaying a
    state gives the same answer. One instance is not meant for concurrent use (its input
    tensor is pre-allocated and reused). The weights are packed at construction: changing the
    model's parameters afterwards does not change the controller.
    """

    def __init__(self, model: InverseModel, mode: str = "closed_loop", p_max: float | None = None):
        if mode not in MODES:
            raise ValueError(f"LSTM controller mode must be 'open_loop' or 'closed_loop', got {mode!r}")
        if model.input_size != 2:
            raise ValueError(f"LSTM controller needs a model with 2 inputs (θ_t, θ_t+1), got {model.input_size}")
        if p_max is None:
            p_max = float(model.metadata.get("p_max", 10e3))
        p_max = float(p_max)
        if not (math.isfinite(p_max) and p_max > 0):
            raise ValueError(f"LSTM controller p_max must be a finite number > 0 Pa, got {p_max!r}")
        self.model = model.eval()
        self.mode = mode
        self.closed_loop = mode == "closed_loop"
        self.p_max = p_max
        for p in self.model.parameters():
            p.requires_grad_(False)
        # per-step work in plain floats: normalise into a pre-allocated tensor through a numpy view
        self._m0, self._m1 = (float(v) for v in model.input_mean)
        self._s0, self._s1 = (float(v) for v in model.input_std)
        self._om, self._os = float(model.output_mean), float(model.output_std)
        # One step of nn.LSTM by hand (PyTorch's gate order i, f, g, o), with the weights packed
        # once: for a single sample this is ~3x faster than calling nn.LSTM (whose oneDNN path
        # costs ~100 us a step on CPU) and gives the same numbers to float32 rounding.
        lstm, H = model.lstm, model.hidden_size
        self._layers = []
        for k in range(model.num_layers):
            w_ih = getattr(lstm, f"weight_ih_l{k}").detach().t().contiguous()
            w_hh = getattr(lstm, f"weight_hh_l{k}").detach().t().contiguous()
            bias = (getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}")).detach().unsqueeze(0)
            self._layers.append((w_ih, w_hh, bias))
        self._g = slice(2 * H, 3 * H)
        self._head_w = model.head.weight.detach().t().contiguous()
        self._head_b = model.head.bias.detach()
        self._x = torch.zeros(1, 2)  # the input, pre-allocated; written through a numpy view
        self._xv = self._x.numpy()

    def initial_state(self) -> LstmState:
        h, c = self.model.zero_state(1)
        return LstmState(h, c)

    def inputs(self, measurement: float, reference_preview) -> tuple[float, float]:
        """The (θ_t, θ_t+1) pair this mode feeds the model [rad]."""
        if len(reference_preview) < 2:
            raise ValueError(f"LSTM controller needs a reference preview of at least 2 points "
                             f"(θʳ(t), θʳ(t+dt)), got {len(reference_preview)}")
        first = float(measurement) if self.closed_loop else float(reference_preview[0])
        return first, float(reference_preview[1])

    def act(self, state: LstmState, measurement: float, reference_preview) -> tuple[float, LstmState]:
        """Pressure for this sample [Pa], clipped to [0, p_max], and the next memory."""
        a, b = self.inputs(measurement, reference_preview)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"LSTM controller: non-finite input (θ_t = {a!r}, θ_t+1 = {b!r})")
        xv = self._xv
        xv[0, 0] = (a - self._m0) / self._s0
        xv[0, 1] = (b - self._m1) / self._s1
        g_slice = self._g
        with torch.no_grad():
            inp, hs, cs = self._x, [], []
            for (w_ih, w_hh, bias), h_prev, c_prev in zip(self._layers, state.h.unbind(0), state.c.unbind(0)):
                z = torch.addmm(bias, inp, w_ih).addmm_(h_prev, w_hh)
                i, f, _, o = z.sigmoid().chunk(4, 1)
                c = torch.addcmul(f * c_prev, i, z[:, g_slice].tanh())
                inp = o * c.tanh()
                hs.append(inp)
                cs.append(c)
            y = torch.addmm(self._head_b, inp, self._head_w).item()
            h, c = torch.stack(hs), torch.stack(cs)
        u = self._om + self._os * y
        u = 0.0 if u < 0.0 else self.p_max if u > self.p_max else u  # finite: LSTM outputs are bounded, weights checked at load
        return u, LstmState(h, c)

    def describe(self) -> str:
        m = self.model
        val = m.metadata.get("provenance", {}).get("validation_loss")
        return (f"LSTM inverse model {m.num_layers}x{m.hidden_size}, mode {self.mode}, p_max {self.p_max:g} Pa"
                + (f", validation loss {val:.3g}" if isinstance(val, (int, float)) else ""))
