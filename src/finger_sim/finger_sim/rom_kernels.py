"""The reduced model's numba kernels: the cubature's forces and tangent, the barrier on the
reconstructed wall nodes, and Newton on one stage's incremental potential, all in q."""
import math

import numba as nb
import numpy as np

from . import contact
from .materials import energy_density, stress_and_tangent


@nb.njit(cache=True)
def _point_F(q, G, p, F):
    for i in range(4):
        s = 0.0
        for j in range(q.shape[0]):
            s += G[p, i, j] * q[j]
        F[i] = s
    F[0] += 1.0
    F[3] += 1.0


@nb.njit(cache=True)
def reduced_energy(law, q, G, w, mu, lam):
    F = np.empty(4)
    W = 0.0
    for p in range(G.shape[0]):
        _point_F(q, G, p, F)
        W += w[p] * energy_density(law, F, mu[p], lam[p])
    return W


@nb.njit(cache=True)
def reduced_force_and_tangent(law, q, G, GT, w, mu, lam, force, tangent, with_tangent):
    """force += sum_p w_p G_p^T P(F_p), tangent += sum_p w_p G_p^T C_p G_p; returns the smallest J.

    GT is G reshaped to (4 m, r) and transposed: both sums are one BLAS product over the points,
    which is what makes a fresh tangent cheap enough to take at every Newton iteration."""
    return reduced_energy_force_tangent(law, q, G, GT, w, mu, lam, force, tangent, with_tangent)[0]


@nb.njit(cache=True)
def reduced_energy_force_tangent(law, q, G, GT, w, mu, lam, force, tangent, with_tangent):
    """reduced_force_and_tangent and the strain energy (reduced_energy's sum, in its order) in
    one pass over the points: (smallest J, energy; inf where an element is inverted)."""
    m, r = G.shape[0], q.shape[0]
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    WP = np.empty(4 * m)
    CG = np.empty((4 * m if with_tangent else 0, r))
    min_J = np.inf
    W = 0.0
    for p in range(m):
        _point_F(q, G, p, F)
        J = stress_and_tangent(law, F, mu[p], lam[p], P, C)
        if J < min_J:
            min_J = J
            if J <= 0.0 and law == 1:
                return J, np.inf
        wp = w[p]
        W += wp * energy_density(law, F, mu[p], lam[p])
        for a in range(4):
            WP[4 * p + a] = wp * P[a]
        if with_tangent:
            for a in range(4):
                c0, c1, c2, c3 = wp * C[a, 0], wp * C[a, 1], wp * C[a, 2], wp * C[a, 3]
                for j in range(r):
                    CG[4 * p + a, j] = c0 * G[p, 0, j] + c1 * G[p, 1, j] + c2 * G[p, 2, j] + c3 * G[p, 3, j]
    force += GT @ WP
    if with_tangent:
        tangent += GT @ CG
    return min_J, W


@nb.njit(cache=True)
def tangent_change(law, q, a, b, eps, G, GT, w, mu, lam):
    """(K(q + eps a) - K(q - eps a)) b / (2 eps), K the cubature's tangent, without forming K.

    F is affine in q (F_p = I + G_p q), so each point's share is w_p G_p^T (C_p(F+) - C_p(F-)) G_p b
    with F+- = F_p +- eps G_p a: two 4 x 4 tangents a point and one BLAS product, where a central
    difference of whole tangents takes two 30 x 1 300 x 30 products (the sensitivities' T)."""
    m, r = G.shape[0], q.shape[0]
    F = np.empty(4)
    Fa = np.empty(4)
    Gb = np.empty(4)
    P = np.empty(4)
    Cp = np.empty((4, 4))
    Cm = np.empty((4, 4))
    Fp = np.empty(4)
    Fm = np.empty(4)
    out = np.empty(4 * m)
    for p in range(m):
        _point_F(q, G, p, F)
        for i in range(4):
            sa = 0.0
            sb = 0.0
            for j in range(r):
                sa += G[p, i, j] * a[j]
                sb += G[p, i, j] * b[j]
            Fa[i] = sa
            Gb[i] = sb
        for i in range(4):
            Fp[i] = F[i] + eps * Fa[i]
            Fm[i] = F[i] - eps * Fa[i]
        stress_and_tangent(law, Fp, mu[p], lam[p], P, Cp)
        stress_and_tangent(law, Fm, mu[p], lam[p], P, Cm)
        scale = w[p] / (2.0 * eps)
        for i in range(4):
            t = 0.0
            for k in range(4):
                t += (Cp[i, k] - Cm[i, k]) * Gb[k]
            out[4 * p + i] = scale * t
    return GT @ out


@nb.njit(cache=True)
def contact_positions(q, X_c, phi_c, out):
    """out (n_c, 2) = the wall nodes' positions X_c + Phi_c q."""
    for c in range(X_c.shape[0]):
        for k in range(2):
            t = X_c[c, k]
            for j in range(q.shape[0]):
                t += phi_c[c, k, j] * q[j]
            out[c, k] = t


@nb.njit(cache=True)
def reduced_contact(xc, phi_c, pairs, dhat, kappa, grad, hess, with_hessian):
    """The barrier over every candidate pair at the wall positions xc (contact.energy's, kappa
    (n_wall,) per wall node): returns its energy [J] and adds its
    reduced gradient (r,) and, with_hessian, its exact reduced Hessian Phi^T H Phi (r, r).
    Only active pairs (d < dhat) cost more than a distance; inf as soon as one pair touches. The
    Hessian is one BLAS product over the active pairs, B^T (H B) with B the pairs' 6 x r rows of
    Phi stacked: a scalar loop over each pair's r x r block cost 70 % of a Newton iteration."""
    r = phi_c.shape[2]
    g = np.empty(6)
    H = np.empty((6, 6))
    Hp = np.empty((6, 6))
    n_pairs = pairs.shape[0]
    B = np.empty((6 * n_pairs if with_hessian else 6, r))
    HB = np.empty((6 * n_pairs if with_hessian else 0, r))
    active = 0
    total = 0.0
    for k in range(n_pairs):
        i, a, b = pairs[k, 0], pairs[k, 1], pairs[k, 2]
        d = contact._distance(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1])
        if d >= dhat:
            continue
        if d <= 0.0:
            return np.inf
        d = contact._distance_derivs(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1], g, H)
        b0, b1, b2 = contact.barrier_derivatives(d, dhat)
        total += kappa[i] * b0
        row = 6 * active if with_hessian else 0
        for n in range(3):
            node = pairs[k, n]
            for c in range(2):
                for j in range(r):
                    B[row + 2 * n + c, j] = phi_c[node, c, j]
        k1 = kappa[i] * b1
        for j in range(r):
            t = 0.0
            for e in range(6):
                t += B[row + e, j] * g[e]
            grad[j] += k1 * t
        if not with_hessian:
            continue
        k2 = kappa[i] * b2
        for e in range(6):
            for f in range(6):
                Hp[e, f] = k2 * g[e] * g[f] + k1 * H[e, f]
        for e in range(6):
            for j in range(r):
                t = 0.0
                for f in range(6):
                    t += Hp[e, f] * B[row + f, j]
                HB[row + e, j] = t
        active += 1
    if with_hessian and active:
        n = 6 * active
        hess += np.ascontiguousarray(B[:n].T) @ HB[:n]
    return total


@nb.njit(cache=True)
def point_force_columns(law, Q, G, w, mu, lam, out):
    """out[s r + j, p] = w_p (G_p^T P(F_p(q_s)))_j: the columns the cubature is fitted on."""
    r = Q.shape[1]
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    for s in range(Q.shape[0]):
        for p in range(G.shape[0]):
            _point_F(Q[s], G, p, F)
            stress_and_tangent(law, F, mu[p], lam[p], P, C)
            for j in range(r):
                out[s * r + j, p] = w[p] * (G[p, 0, j] * P[0] + G[p, 1, j] * P[1] + G[p, 2, j] * P[2]
                                            + G[p, 3, j] * P[3])


@nb.njit(cache=True)
def _near_pairs(xc, pairs, limit):
    """The candidate pairs closer than ``limit`` [m] at the wall positions xc (rows of pairs)."""
    keep = np.empty(pairs.shape[0], np.int64)
    n = 0
    for k in range(pairs.shape[0]):
        i, a, b = pairs[k, 0], pairs[k, 1], pairs[k, 2]
        if contact._distance(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1]) < limit:
            keep[n] = k
            n += 1
    return pairs[keep[:n]].copy()


@nb.njit(cache=True)
def near_step(xc, dxc, pairs, anchor, near, limit, half):
    """(largest safe step fraction of the motion xc + t dxc, near pairs): contact.max_step over the
    near list where it covers the motion, over every pair otherwise; the list is remade at xc
    (and anchor overwritten) when xc has moved more than ``half`` from the anchor."""
    if _moved(xc, anchor, np.zeros_like(xc)) > half:
        anchor[:, :] = xc
        near = _near_pairs(xc, pairs, limit)
    use = near if _moved(xc, anchor, dxc) <= half else pairs
    return contact.max_step(xc, dxc, use[:, 0].copy(), use[:, 1:].copy()), near


@nb.njit(cache=True)
def _moved(xc, anchor, dxc):
    """The farthest any wall node is from ``anchor`` along xc + t dxc, t in [0, 1] (a bound)."""
    far = 0.0
    for c in range(xc.shape[0]):
        d = math.hypot(xc[c, 0] - anchor[c, 0], xc[c, 1] - anchor[c, 1]) + math.hypot(dxc[c, 0], dxc[c, 1])
        if d > far:
            far = d
    return far


NEAR_MARGIN = 1e-3
"""[m] a stage works on the pairs closer than dhat + this at an anchor position: while no wall
node is farther than half of it from the anchor, no other pair can come within dhat (a pair's
distance falls by at most the motion of its node plus that of its segment's faster end)."""


@nb.njit(cache=True)
def _inertial_terms(q, q_n, diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv):
    """The stage potential's terms other than the strain energy and the barrier: inertia, the
    stage's right-hand side, the pressure's work on the exact chamber area, Rayleigh damping."""
    dq = q - q_n
    E = 0.5 * diag * (dq @ dq) - dq @ rhs - pA * (area0 + area_grad @ q + 0.5 * (q @ (area_hess @ q)))
    if bcv != 0.0:
        E += 0.5 * bcv * (dq @ (K_n @ dq))
    return E


@nb.njit(cache=True)
def angle_size(q, dq, tip_rest, tip_phi, rms_scale):
    """[rad] the size of a change dq at q, as error control measures it (finger_sim.stepping): the
    tip angle's change, or the rms displacement (|dq| times rms_scale) over the finger's length."""
    d0 = tip_rest[0]
    d1 = tip_rest[1]
    e0 = 0.0
    e1 = 0.0
    for j in range(q.shape[0]):
        d0 += tip_phi[0, j] * q[j]
        d1 += tip_phi[1, j] * q[j]
        e0 += tip_phi[0, j] * dq[j]
        e1 += tip_phi[1, j] * dq[j]
    tip = abs(d0 * e1 - d1 * e0) / (d0 * d0 + d1 * d1)
    return max(tip, math.sqrt(dq @ dq) * rms_scale)


SHARE_RESIDUAL = 100.0
"""Newton stopped by its estimated distance (step_tol) also needs its residual within this many
times the residual tolerance: the estimate alone, read from two increments, once stopped a stage
0.032 deg short (a chord iteration's rate misread; the oracle on `test`, 2026-12-24)."""

CHORD_CONTRACTION = 0.25
"""newton_stage's chord iterations go on while each cuts the residual at least fourfold."""

NEWTON_OK, NEWTON_NONFINITE, NEWTON_NO_DESCENT, NEWTON_MAX_ITERATIONS, NEWTON_TOUCH = 0, 1, 2, 3, 4


@nb.njit(cache=True)
def newton_stage(law, G, GT, w, mu, lam, X_c, phi_c, pairs, dhat, kappa,
                 area0, area_grad, area_hess, q_n, x0, f, K, min_J, W0, diag, rhs, pA, K_n, bcv,
                 atol, rtol, max_iterations, energy_resolution, anchor, near, reuse_tangent,
                 tip_rest, tip_phi, rms_scale, step_tol):
    """Newton's method on one stage's incremental potential, all in q: a fresh tangent at every
    iterate (one BLAS product over the cubature), the barrier's exact Hessian, a diagonal shift
    where the step does not descend, a continuous collision test before an Armijo line search.

    Each line-search trial is evaluated in one pass: the strain energy with the force and the
    tangent, the barrier with its gradient and Hessian. A trial is accepted about 97 % of the
    time, and then the next iteration needs exactly those; only a rejected trial wastes them.
    f, K, min_J, W0: the internal force, tangent, smallest J and strain energy at x0; f, K and
    min_J are overwritten with those at the result. anchor and near: the wall positions at which
    the list of near pairs was made, and that list; both carry over from stage to stage (anchor
    is updated in place, the list returned).

    reuse_tangent: iterate with the strain tangent K given at x0 (a chord method; the barrier's
    Hessian stays exact), each trial then costing the force without the tangent. Where the
    residual falls by less than CHORD_CONTRACTION in an iteration, or a step does not descend,
    the tangent is taken afresh at the iterate and Newton goes on in full.
    step_tol > 0 [rad] (solver.newton_share times solver.tolerance): converged also once the
    estimated distance to the solution, in angle_size's measure, is below it: theta / (1 - theta)
    times the last increment, theta the ratio of the last two: it needs two full steps in a row,
    since a line search's short step says nothing of the distance left, and a chord iteration's
    one step nothing of its rate (one step's increment as the estimate was 3 times short with
    backward Euler); and with the residual within SHARE_RESIDUAL times the residual tolerance.
    0: by the residual alone.
    Returns (status, x, iterations, residual norm, near pairs, whether K is the tangent at x);
    status is one of NEWTON_*."""
    r = q_n.shape[0]
    n_pairs = pairs.shape[0]
    x = x0.copy()
    xc = np.empty((X_c.shape[0], 2))
    xt = np.empty((X_c.shape[0], 2))
    dxc = np.empty((X_c.shape[0], 2))
    zero_c = np.zeros((X_c.shape[0], 2))
    gc = np.zeros(r)
    Hc = np.zeros((r, r))
    f_t, K_t, g_t, H_t = np.empty(r), np.empty((r, r)), np.empty(r), np.empty((r, r))
    eye = np.eye(r)
    ref = -1.0
    rnorm = np.inf
    half = 0.5 * NEAR_MARGIN
    E_x = np.inf
    if n_pairs:
        contact_positions(x, X_c, phi_c, xc)
        if _moved(xc, anchor, zero_c) > half:
            anchor[:, :] = xc
            near = _near_pairs(xc, pairs, dhat + NEAR_MARGIN)
        Ec = reduced_contact(xc, phi_c, near, dhat, kappa, gc, Hc, True)
        if not np.isfinite(Ec):
            return NEWTON_TOUCH, x, 0, rnorm, near, not reuse_tangent
        E_x = Ec
    E_x += W0 + _inertial_terms(x, q_n, diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv)
    fresh = not reuse_tangent  # K is the tangent at x
    previous = np.inf
    last_increment = np.inf
    estimate = np.inf  # [rad] the distance to the solution left after the last step
    for it in range(1, max_iterations + 1):
        dq = x - q_n
        load = pA * (area_grad + area_hess @ x)
        res = diag * dq - rhs + f + gc - load
        if bcv != 0.0:
            res += bcv * (K_n @ dq)
        if ref < 0.0:
            ref = max(np.linalg.norm(load), np.linalg.norm(rhs), atol)
        rnorm = np.linalg.norm(res)
        if not np.isfinite(rnorm):
            return NEWTON_NONFINITE, x, it - 1, rnorm, near, fresh
        if rnorm <= atol or rnorm <= rtol * ref:
            return NEWTON_OK, x, it - 1, rnorm, near, fresh
        if estimate <= step_tol and rnorm <= SHARE_RESIDUAL * rtol * ref:
            return NEWTON_OK, x, it - 1, rnorm, near, fresh
        if not fresh and rnorm > CHORD_CONTRACTION * previous:  # the chord is too slow here
            fresh = _retangent(law, x, G, GT, w, mu, lam, K, f_t)
        previous = rnorm
        A = K + Hc + diag * eye - pA * area_hess
        if bcv != 0.0:
            A += bcv * K_n
        step = np.linalg.solve(A, -res)
        if not fresh and not res @ step < 0.0:
            fresh = _retangent(law, x, G, GT, w, mu, lam, K, f_t)
            A = K + Hc + diag * eye - pA * area_hess
            if bcv != 0.0:
                A += bcv * K_n
            step = np.linalg.solve(A, -res)
        if not res @ step < 0.0:  # indefinite: shift the diagonal until the step descends
            big = np.abs(np.diag(A)).max()
            for shift in (1e-2, 1e-1, 1.0, 10.0, 100.0):
                step = np.linalg.solve(A + shift * big * eye, -res)
                if res @ step < 0.0:
                    break
        t = 1.0
        use = near
        if n_pairs:
            contact_positions(step, zero_c, phi_c, dxc)
            if _moved(xc, anchor, dxc) > half:  # the step leaves where the near list holds every pair that matters
                use = pairs
            t = contact.max_step(xc, dxc, use[:, 0].copy(), use[:, 1:].copy())
        slope = res @ step
        accepted = False
        trial = x
        E1 = np.inf
        mj = np.inf
        for _ in range(30):
            trial = x + t * step
            f_t[:] = 0.0
            K_t[:, :] = 0.0
            mj, W = reduced_energy_force_tangent(law, trial, G, GT, w, mu, lam, f_t, K_t, fresh)
            E1 = W
            if np.isfinite(W) and n_pairs:
                g_t[:] = 0.0
                H_t[:, :] = 0.0
                contact_positions(trial, X_c, phi_c, xt)
                E1 += reduced_contact(xt, phi_c, use, dhat, kappa, g_t, H_t, True)
            if np.isfinite(E1):
                E1 += _inertial_terms(trial, q_n, diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv)
            if E1 <= E_x + 1e-4 * t * slope or (-slope <= energy_resolution and np.isfinite(E1)):
                accepted = True
                break
            t *= 0.5
        if not accepted:
            return NEWTON_NO_DESCENT, x, it - 1, rnorm, near, fresh
        # the true energy either way: pairs off the near list add 0 where it covers
        estimate = np.inf
        if step_tol > 0.0 and t == 1.0:
            increment = angle_size(x, step, tip_rest, tip_phi, rms_scale)
            if last_increment < np.inf:
                theta = increment / last_increment
                if theta < 1.0:
                    estimate = theta / (1.0 - theta) * increment
            last_increment = increment
        else:  # a damped step says nothing of the distance left: the estimate starts again
            last_increment = np.inf
        x, E_x = trial, E1
        f[:], min_J[0] = f_t, mj
        if fresh:
            K[:, :] = K_t
        if n_pairs:
            gc[:], Hc[:, :], xc[:, :] = g_t, H_t, xt
            if _moved(xc, anchor, zero_c) > half:
                anchor[:, :] = xc
                near = _near_pairs(xc, pairs, dhat + NEAR_MARGIN)
    return NEWTON_MAX_ITERATIONS, x, max_iterations, rnorm, near, fresh


@nb.njit(cache=True)
def _retangent(law, x, G, GT, w, mu, lam, K, scratch):
    """K = the cubature's tangent at x (its force, which the caller has, goes to scratch); True."""
    scratch[:] = 0.0
    K[:, :] = 0.0
    reduced_energy_force_tangent(law, x, G, GT, w, mu, lam, scratch, K, True)
    return True
