"""The finite memory controller: the pressure increment is a weighted sum of the last errors.

With the tracking error e_t = theta_t - theta^r_t (the paper's sign) and k memory units,
the controller keeps [e_t, e_{t-1}, ..., e_{t-k}] (the current error plus k stored ones,
k + 1 taps) and the last pressure u_{t-1}:

    a_t = scale * act(w . [e_t ... e_{t-k}] + b) + offset   act: tanh, sigmoid or linear
    u_t = clip(u_{t-1} + a_t, 0, p_max)

An incremental PI is the linear FMC with one memory unit: with e' = -e (reference minus
measurement), u_t = u_{t-1} + Kp (e'_t - e'_{t-1}) + Ki dt e'_t, so w = [-(Kp + Ki dt), Kp],
b = 0. The clip of u is the anti-windup: the integrator is u itself and never leaves [0, p_max].
The shipped FMC-DDPG, FMC-SAC and direct FMC weights use tanh (the direct FMC's default search is
the exact gradient, trainer.adjoint, with CMA-ES kept as the gradient-free method; the shipped
fmc_direct.yaml was found by CMA-ES, as its provenance says); the FMC-DQN is the discrete FMC
below (argmax over increments, with a sigmoid hidden layer).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np



def sigmoid(z):
    """1 / (1 + exp(-z)) for a number or an array, without overflow for large |z|."""
    return 0.5 * (1.0 + np.tanh(0.5 * z))


ACTIVATIONS = {
    "linear": lambda z: z,
    "tanh": math.tanh,
    "sigmoid": lambda z: float(sigmoid(z)),
}


def is_finite_number(v) -> bool:
    """A real number (not a bool) that is finite: what every weight, gain and limit must be."""
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _check_p_max(p_max: float) -> None:
    if p_max <= 0:
        raise ValueError(f"FMC p_max must be > 0 Pa, got {p_max}")


@dataclass(frozen=True)
class FmcState:
    """The controller's memory: errors newest first [rad], and the last pressure [Pa]."""

    errors: tuple[float, ...]
    pressure: float = 0.0


class _ErrorMemory:
    """What both FMCs share: the memory of the current and k past errors, the increment added to
    the last pressure and clipped to [0, p_max], and the controller contract."""

    def initial_state(self, pressure: float = 0.0) -> FmcState:
        return FmcState(tuple([0.0] * (self.memory_units + 1)), float(pressure))

    def step(self, state: FmcState, measurement: float, reference: float) -> tuple[float, FmcState]:
        """Pressure for this sample [Pa] and the next memory."""
        errors = (float(measurement) - float(reference),) + state.errors[:-1]
        u = min(max(state.pressure + self.increment(errors), 0.0), self.p_max)
        return u, FmcState(errors, u)

    def act(self, state: FmcState, measurement: float, reference_preview) -> tuple[float, FmcState]:
        """The controller contract: the FMC uses the reference of this sample, preview[0]."""
        return self.step(state, measurement, reference_preview[0])


@dataclass(frozen=True)
class FiniteMemoryController(_ErrorMemory):
    weights: tuple[float, ...]
    """w_0 (current error) ... w_k [Pa/rad before the activation and scale]."""
    bias: float = 0.0
    activation: str = "linear"
    scale: float = 1.0
    """Pressure increment for a unit activation output [Pa]."""
    p_max: float = 10e3
    """Pressure limit [Pa] the output is clipped to."""
    provenance: dict = field(default_factory=dict, compare=False)
    offset: float = 0.0
    """Added to the increment [Pa]: -scale/2 centres a sigmoid so it can lower the pressure too."""

    def __post_init__(self):
        if len(self.weights) < 1:
            raise ValueError("an FMC needs at least one weight")
        values = list(self.weights) + [self.bias, self.scale, self.p_max, self.offset]
        if not all(is_finite_number(v) for v in values):
            raise ValueError(f"FMC weights, bias, scale and p_max must be finite numbers, got {values}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"FMC activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}")
        _check_p_max(self.p_max)

    @property
    def memory_units(self) -> int:
        """k: the stored past errors (the current error is a tap, not a memory unit)."""
        return len(self.weights) - 1

    def increment(self, errors) -> float:
        """a_t [Pa] for an error memory [rad], newest first."""
        z = float(np.dot(self.weights, errors)) + self.bias
        return self.scale * ACTIVATIONS[self.activation](z) + self.offset


@dataclass(frozen=True)
class DiscreteFiniteMemoryController(_ErrorMemory):
    """The FMC a DQN makes: one score per increment from the error memory; the best one applies.

        h   = sigmoid(V . [e_t ... e_{t-k}] + c)     (the paper's sigmoid: a hidden layer, optional)
        q_j = W_j . h + b_j                            (without the hidden layer: W_j . [e_t ... e_{t-k}] + b_j)
        a_t = F[argmax_j q_j],   u_t = clip(u_{t-1} + a_t, 0, p_max)

    (the paper's Algorithm 2 with its action set F = [f_0 ... f_m]; q is the DQN's Q-network over
    the error memory, so the increment is still a function of the current and k past errors only).
    """

    weights: tuple[tuple[float, ...], ...]
    """One row per increment: W_j, over the hidden units (or over the errors [1/rad], w_j0 on the
    current error, without a hidden layer)."""
    bias: tuple[float, ...]
    increments: tuple[float, ...]
    """F: the pressure increments [Pa] the controller chooses from."""
    p_max: float = 10e3
    provenance: dict = field(default_factory=dict, compare=False)
    activation: str = "argmax"
    hidden_weights: tuple[tuple[float, ...], ...] = ()
    """V: one row of k + 1 numbers [1/rad] per sigmoid hidden unit; () for none."""
    hidden_bias: tuple[float, ...] = ()

    def __post_init__(self):
        m = len(self.increments)
        if m < 2 or len(self.weights) != m or len(self.bias) != m:
            raise ValueError(f"a discrete FMC needs one weight row and one bias per increment, at least 2; "
                             f"got {len(self.weights)} rows, {len(self.bias)} biases, {m} increments")
        taps = {len(row) for row in self.weights}
        if len(taps) != 1 or taps == {0}:
            raise ValueError(f"every weight row must have the same number (>= 1) of taps, got {sorted(taps)}")
        if self.hidden_weights or self.hidden_bias:
            units = len(self.hidden_weights)
            if len(self.hidden_bias) != units or taps != {units}:
                raise ValueError(f"a hidden layer of {units} units needs {units} hidden biases and weight rows of "
                                 f"{units}; got {len(self.hidden_bias)} biases and rows of {sorted(taps)}")
            if len({len(row) for row in self.hidden_weights}) != 1 or not self.hidden_weights[0]:
                raise ValueError("every hidden weight row must have the same number (>= 1) of taps")
        values = [v for row in self.weights + self.hidden_weights for v in row] + list(self.bias) \
            + list(self.hidden_bias) + list(self.increments) + [self.p_max]
        if not all(is_finite_number(v) for v in values):
            raise ValueError("discrete FMC weights, biases, increments and p_max must be finite numbers")
        _check_p_max(self.p_max)

    @property
    def memory_units(self) -> int:
        return len((self.hidden_weights or self.weights)[0]) - 1

    def scores(self, errors) -> np.ndarray:
        """q_j for an error memory [rad], newest first."""
        x = np.asarray(errors, float)
        if self.hidden_weights:
            z = np.asarray(self.hidden_weights) @ x + np.asarray(self.hidden_bias)
            x = sigmoid(z)
        return np.asarray(self.weights) @ x + np.asarray(self.bias)

    def increment(self, errors) -> float:
        """F[argmax_j q_j] [Pa] for an error memory [rad], newest first."""
        return self.increments[int(np.argmax(self.scores(errors)))]


def pid_controller(kp: float, ki: float, kd: float, dt: float, p_max: float = 10e3,
                   provenance: dict | None = None) -> FiniteMemoryController:
    """Incremental PID as a three-tap FMC: du = Kp de' + Ki dt e' + Kd/dt (e'_t - 2 e'_{t-1} + e'_{t-2})."""
    c = pi_controller(kp, ki, dt, p_max)
    if not is_finite_number(kd):
        raise ValueError(f"PID kd must be a finite number, got {kd!r}")
    w0, w1 = c.weights
    return FiniteMemoryController((w0 - kd / dt, w1 + 2 * kd / dt, -kd / dt), 0.0, "linear", 1.0, p_max,
                                  dict(provenance or {}, kind="pid", kp=kp, ki=ki, kd=kd, dt=dt))


def pi_controller(kp: float, ki: float, dt: float, p_max: float = 10e3, provenance: dict | None = None
                  ) -> FiniteMemoryController:
    """Incremental PI, gains in physical units: kp [Pa/rad], ki [Pa/(rad s)], dt [s]."""
    for name, v in (("kp", kp), ("ki", ki), ("dt", dt)):
        if not is_finite_number(v):
            raise ValueError(f"PI {name} must be a finite number, got {v!r}")
    if dt <= 0:
        raise ValueError(f"PI dt must be > 0 s, got {dt}")
    return FiniteMemoryController((-(kp + ki * dt), kp), 0.0, "linear", 1.0, p_max,
                                  dict(provenance or {}, kind="pi", kp=kp, ki=ki, dt=dt))
