"""The FMC class's ceiling by exact gradients: the closed loop differentiated through the plant.

The loop is the FMC of FMC-DDPG's class (k + 1 taps w, tanh, bound s, no bias) on the plant:

    e_k = theta_k - r_k,   z_k = w . [e_k ... e_{k-K}],   u_k = clip(u_{k-1} + s tanh(z_k), 0, p_max),
    x_{k+1} = step(x_k, u_k),   theta_k = tip(x_k)

and it is differentiated for two costs:

- ``score`` (the default): the validation objective itself (trainer.objective), the geometric mean
  over the references of (mean |e| - the oracle's + the chatter charge on the RMS pressure step),
  which selects every trained row. Its gradient is exact wherever it exists (|e| by its sign).
- ``smooth``: J = mean_k e_k^2 + rho mean_{k >= settle} (u_k - u_{k-1})^2, the paper's reward
  (-1000 e^2 per step, up to the scale) with a charge for pressure chatter. It is not the
  selection's score: on the physical finger, L-BFGS-B on it improved the score by 2.6 % where
  FMC-SAC found 8 % (docs/reproduction.md), so the ceiling is now taken on the score.

A gradient is one forward run and a reverse sweep per quantity: the plant's part by its step
sensitivities (finger_sim.sensitivity: one adjoint solve per stage, in the reduced model's q on
the default plant), the controller's by hand (a few lines, below). scipy's L-BFGS-B then follows it
from the tuned PI (``descend``); the result is scored by the same validation objective as every
trained row, and CMA-ES (trainer.direct) stays as the check that needs no gradient.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from finger_sim import FingerSim, StepFailedError
from finger_sim.sensitivity import linearisation, step_and_sensitivity

from .envs import RAMP_IN, blend_in
from .objective import CHATTER_DEG_PER_KPA, EXCESS_FLOOR_DEG, SETTLE_S, geometric_mean

CHATTER_WEIGHT = 1e-9
"""rho [rad^2 / Pa^2]: a pressure step of 1 kPa costs as much as an error of 1.8 deg (the objective's
chatter charge is of the same order: objective.CHATTER_DEG_PER_KPA)."""


@dataclass
class LoopGradient:
    cost: float
    gradient: np.ndarray
    """dJ/dw, one per tap [per (1/rad)]."""
    error_deg: float
    """the paper's mean |e| along the run [deg]."""
    rms_step_kpa: float


@dataclass
class _Run:
    """One forward run of the closed loop, kept for its reverse sweeps."""

    lin: object
    sens: list
    thetas_q: list
    w: np.ndarray
    scale: float
    e: np.ndarray
    z: np.ndarray
    m: np.ndarray
    """1 where the increment is not clipped (the clip's derivative), else 0."""
    du: np.ndarray
    """u_k - u_{k-1}, u_{-1} = 0."""


def _forward(sim: FingerSim, taps, scale: float, reference, steps: int, ramp_in: float) -> _Run:
    """The closed loop from rest on ``reference`` (blended in over ``ramp_in`` s), each step with its
    sensitivity (StepFailedError: the caller's)."""
    model = sim.model
    w = np.asarray(taps, float)
    p_max = model.config.limits.p_max
    dt = model.config.solver.dt
    lin = linearisation(model)
    state = model.initial_state()
    theta = model.observe(state).tip_angle
    target = blend_in(reference, theta, ramp_in) if ramp_in > 0 else reference
    E = np.zeros(len(w))
    u_prev = 0.0
    e, z, m, u, thetas_q, sens = [], [], [], [], [], []
    for k in range(steps):
        ek = theta - float(target(k * dt))
        E = np.concatenate([[ek], E[:-1]])
        zk = float(w @ E)
        pre = u_prev + scale * math.tanh(zk)
        uk = min(max(pre, 0.0), p_max)
        result, sensitivity = step_and_sensitivity(model, state, uk)
        sens.append(sensitivity)
        thetas_q.append(lin.coordinates(state)[0])
        e.append(ek), z.append(zk), m.append(1.0 if 0.0 < pre < p_max else 0.0), u.append(uk)
        state, u_prev = result.state, uk
        theta = result.observation.tip_angle
    u = np.asarray(u)
    return _Run(lin, sens, thetas_q, w, scale, np.asarray(e), np.asarray(z), np.asarray(m),
                np.diff(np.concatenate([[0.0], u])))


def _reverse(run: _Run, g_e, g_du) -> np.ndarray:
    """dJ/dw of any J of the run's errors and pressure steps, from dJ/de_k (``g_e``) and dJ/d(du_k)
    (``g_du``): one reverse sweep through the controller and the plant's step sensitivities."""
    steps, taps_n = len(run.e), len(run.w)
    g_e = np.array(g_e, float)
    g_w = np.zeros(taps_n)
    gx, gv = np.zeros(run.lin.n), np.zeros(run.lin.n)
    u_bar_next = 0.0  # adjoint of u_{k+1} as it reaches u_k (through u_{k+1} = clip(u_k + ...))
    for k in range(steps - 1, -1, -1):
        g_uk, gx, gv = run.sens[k].vjp_vec(gx, gv)
        # u_k reaches J through the plant, through u_{k+1}, and through du_k and du_{k+1}
        u_bar = g_uk + u_bar_next + g_du[k] - (g_du[k + 1] if k + 1 < steps else 0.0)
        z_bar = run.m[k] * u_bar * run.scale * (1.0 - math.tanh(run.z[k]) ** 2)
        for j in range(taps_n):
            if k - j >= 0:
                g_w[j] += z_bar * run.e[k - j]
                g_e[k - j] += z_bar * run.w[j]
        u_bar_next = run.m[k] * u_bar
        # e_k is complete now (z_k ... z_{k+K} are done): it reaches x_k through theta_k
        gx = gx + g_e[k] * run.lin.tip_gradient(run.thetas_q[k])
    return g_w


def _rms_step_kpa(run: _Run, settle: int) -> float:
    chatter = run.du[settle:]
    return float(np.sqrt(np.mean(chatter ** 2))) / 1e3 if len(chatter) else 0.0


def loop_cost_and_gradient(sim: FingerSim, taps, scale: float, reference, steps: int, ramp_in: float = RAMP_IN,
                           settle: int = 20, rho: float = CHATTER_WEIGHT) -> LoopGradient:
    """J and dJ/dw of the closed loop from rest on ``reference`` (blended in over ``ramp_in`` s)."""
    run = _forward(sim, taps, scale, reference, steps, ramp_in)
    chatter = run.du[settle:]
    cost = float(np.mean(run.e ** 2)) + (rho * float(np.mean(chatter ** 2)) if len(chatter) else 0.0)
    g_du = np.zeros(steps)
    g_du[settle:] = 2.0 * rho * chatter / max(len(chatter), 1)
    gradient = _reverse(run, 2.0 * run.e / steps, g_du)
    return LoopGradient(cost, gradient, math.degrees(float(np.mean(np.abs(run.e)))), _rms_step_kpa(run, settle))


@dataclass
class ScoreParts:
    """One reference's part of the selection score (trainer.objective) and their gradients."""

    error_deg: float
    """the paper's mean |e| [deg]."""
    rms_step_kpa: float
    """the RMS pressure step after the first ``settle`` steps [kPa]."""
    error_gradient: np.ndarray
    """d error_deg / dw."""
    rms_gradient: np.ndarray
    """d rms_step_kpa / dw."""


def loop_score_parts(sim: FingerSim, taps, scale: float, reference, steps: int, ramp_in: float = RAMP_IN,
                     settle: int | None = None) -> ScoreParts:
    """The closed loop's mean |e| and RMS pressure step, as the validation objective takes them,
    with their exact gradients (one forward run, two reverse sweeps). |e| is differentiated where
    e != 0, its sign; that is the score's derivative almost everywhere."""
    if settle is None:
        settle = int(round(SETTLE_S / sim.model.config.solver.dt))
    run = _forward(sim, taps, scale, reference, steps, ramp_in)
    error = math.degrees(float(np.mean(np.abs(run.e))))
    error_gradient = _reverse(run, np.degrees(np.sign(run.e)) / steps, np.zeros(steps))
    rms = _rms_step_kpa(run, settle)
    g_du = np.zeros(steps)
    if rms > 0.0:  # d/dc_k sqrt(mean c^2) / 1e3 = c_k / (n sqrt(mean c^2)) / 1e3
        chatter = run.du[settle:]
        g_du[settle:] = chatter / (len(chatter) * rms * 1e3) / 1e3
    rms_gradient = _reverse(run, np.zeros(steps), g_du) if rms > 0.0 else np.zeros(len(run.w))
    return ScoreParts(error, rms, error_gradient, rms_gradient)


def score_and_gradient(parts, floors) -> tuple[float, np.ndarray]:
    """The validation objective's score (ValidationObjective.excess, geometric_mean) of the references'
    parts, and its gradient: S = exp(mean_i log x_i), x_i = max(a_i - f_i, floor) + c R_i, so
    dS/dw = S / n sum_i (1[a_i - f_i > floor] da_i/dw + c dR_i/dw) / x_i."""
    n = len(parts)
    excess = [max(p.error_deg - f, EXCESS_FLOOR_DEG) + CHATTER_DEG_PER_KPA * p.rms_step_kpa
              for p, f in zip(parts, floors)]
    score = geometric_mean(excess)
    gradient = np.zeros(len(parts[0].error_gradient))
    for p, f, x in zip(parts, floors, excess):
        active = 1.0 if p.error_deg - f > EXCESS_FLOOR_DEG else 0.0
        gradient += (active * p.error_gradient + CHATTER_DEG_PER_KPA * p.rms_gradient) / x
    return score, score / n * gradient


def mean_cost_and_gradient(sim: FingerSim, taps, scale: float, references, steps: int):
    """(mean J, mean dJ/dw) of the smooth cost over ``references``; None where the finger refuses the
    candidate (a step failed: there is no gradient of a failed run)."""
    total, grad = 0.0, np.zeros(len(taps))
    try:
        for ref in references:
            g = loop_cost_and_gradient(sim, taps, scale, ref, steps)
            total += g.cost / len(references)
            grad += g.gradient / len(references)
    except StepFailedError:
        return None
    return total, grad


def references_score_parts(sim: FingerSim, taps, scale: float, references, steps: int):
    """[ScoreParts] of each reference (loop_score_parts); None where the finger refuses the candidate."""
    try:
        return [loop_score_parts(sim, taps, scale, ref, steps) for ref in references]
    except StepFailedError:
        return None


def descend(evaluate, start_taps, iterations: int = 30, progress=None) -> dict:
    """L-BFGS-B from ``start_taps`` on ``evaluate(taps)`` -> (cost, dcost/dtaps), or None for a
    candidate the finger refuses (mean_cost_and_gradient, or its references spread over processes:
    trainer.direct); returns the best taps evaluated and the history."""
    from scipy.optimize import minimize

    history = []
    x0 = np.asarray(start_taps, float)
    unit = np.max(np.abs(x0)) or 1.0  # the search in units of the start's largest tap, the cost in the start's
    norm = []

    def fun(y):
        taps = y * unit
        found = evaluate(taps)
        if found is None:
            return 1e3, np.zeros_like(y)  # a candidate the finger refuses: uphill, no direction
        total, grad = found
        history.append(dict(evaluation=len(history) + 1, cost=total, taps=[float(t) for t in taps]))
        if progress:
            progress(history[-1])
        if not norm:
            norm.append(total if total > 0 else 1.0)
        return total / norm[0], grad * unit / norm[0]

    result = minimize(fun, x0 / unit, jac=True, method="L-BFGS-B", options=dict(maxiter=iterations))
    best = min(history, key=lambda h: h["cost"])
    return dict(taps=best["taps"], cost=best["cost"], start_cost=history[0]["cost"], evaluations=len(history),
                history=history, message=str(result.message))
