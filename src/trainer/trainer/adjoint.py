"""The FMC class's ceiling by exact gradients: the closed loop differentiated through the plant.

The loop is the FMC of FMC-DDPG's class (k + 1 taps w, tanh, bound s, no bias) on the plant:

    e_k = theta_k - r_k,   z_k = w . [e_k ... e_{k-K}],   u_k = clip(u_{k-1} + s tanh(z_k), 0, p_max),
    x_{k+1} = step(x_k, u_k),   theta_k = tip(x_k)

and its cost on a reference is smooth: J = mean_k e_k^2 + rho mean_{k >= settle} (u_k - u_{k-1})^2,
the paper's reward (-1000 e^2 per step, up to the scale) with a charge for pressure chatter. The
gradient dJ/dw is one forward run and one reverse sweep: the plant's part by its step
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


def loop_cost_and_gradient(sim: FingerSim, taps, scale: float, reference, steps: int, ramp_in: float = RAMP_IN,
                           settle: int = 20, rho: float = CHATTER_WEIGHT) -> LoopGradient:
    """J and dJ/dw of the closed loop from rest on ``reference`` (blended in over ``ramp_in`` s)."""
    model = sim.model
    w = np.asarray(taps, float)
    taps_n = len(w)
    dt, p_max = model.config.solver.dt, model.config.limits.p_max
    lin = linearisation(model)
    state = model.initial_state()
    theta = model.observe(state).tip_angle
    target = blend_in(reference, theta, ramp_in) if ramp_in > 0 else reference
    E = np.zeros(taps_n)
    u_prev = 0.0
    e, z, m, u, thetas_q, sens = [], [], [], [], [], []
    for k in range(steps):
        ek = theta - float(target(k * dt))
        E = np.concatenate([[ek], E[:-1]])
        zk = float(w @ E)
        pre = u_prev + scale * math.tanh(zk)
        uk = min(max(pre, 0.0), p_max)
        result, sensitivity = step_and_sensitivity(model, state, uk)  # StepFailedError: the caller's
        sens.append(sensitivity)
        thetas_q.append(lin.coordinates(state)[0])
        e.append(ek), z.append(zk), m.append(1.0 if 0.0 < pre < p_max else 0.0), u.append(uk)
        state, u_prev = result.state, uk
        theta = result.observation.tip_angle
    e, z, m, u = map(np.asarray, (e, z, m, u))
    du = np.diff(np.concatenate([[0.0], u]))
    chatter = du[settle:]
    cost = float(np.mean(e ** 2)) + (rho * float(np.mean(chatter ** 2)) if len(chatter) else 0.0)
    # reverse sweep
    n_c = max(len(chatter), 1)
    g_du = np.zeros(steps)
    g_du[settle:] = 2.0 * rho * du[settle:] / n_c  # dJ/d(du_k)
    g_e = 2.0 * e / steps
    g_w = np.zeros(taps_n)
    gx, gv = np.zeros(lin.n), np.zeros(lin.n)
    u_bar_next = 0.0  # adjoint of u_{k+1} as it reaches u_k (through u_{k+1} = clip(u_k + ...))
    for k in range(steps - 1, -1, -1):
        g_uk, gx, gv = sens[k].vjp_vec(gx, gv)
        # u_k reaches J through the plant, through u_{k+1}, and through du_k and du_{k+1}
        u_bar = g_uk + u_bar_next + g_du[k] - (g_du[k + 1] if k + 1 < steps else 0.0)
        z_bar = m[k] * u_bar * scale * (1.0 - math.tanh(z[k]) ** 2)
        for j in range(taps_n):
            if k - j >= 0:
                g_w[j] += z_bar * e[k - j]
                g_e[k - j] += z_bar * w[j]
        u_bar_next = m[k] * u_bar
        # e_k is complete now (z_k ... z_{k+K} are done): it reaches x_k through theta_k
        gx = gx + g_e[k] * lin.tip_gradient(thetas_q[k])
    rms = float(np.sqrt(np.mean(chatter ** 2))) / 1e3 if len(chatter) else 0.0
    return LoopGradient(cost, g_w, math.degrees(float(np.mean(np.abs(e)))), rms)


def mean_cost_and_gradient(sim: FingerSim, taps, scale: float, references, steps: int):
    """(mean J, mean dJ/dw) of the closed loop over ``references``; None where the finger refuses the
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
