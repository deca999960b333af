"""Plane-strain material laws for linear triangles: energy density, first Piola stress, its derivative.

A deformation gradient F (2x2, the out-of-plane stretch is 1) is flattened as
[F00, F01, F10, F11]; C = dP/dF is the matching 4x4 matrix. Both laws are hyperelastic,
so C is symmetric and the assembled tangent is too.

- ``corotational``: linear elasticity in the element's rotated frame, F = R S by polar
  decomposition, psi = mu |S - I|^2 + lam/2 tr(S - I)^2. It is SOFA's corotational
  "large" idea with the polar rotation (SOFA's "large" takes the frame of an edge), which
  makes the force the exact gradient of an energy and gives a closed-form tangent.
- ``neo_hookean``: compressible Neo-Hookean, psi = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2,
  with I1 = tr(F^T F) + 1 in plane strain. It is undefined for J <= 0 (energy -> inf).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

COROTATIONAL, NEO_HOOKEAN = 0, 1
LAWS = {"corotational": COROTATIONAL, "neo_hookean": NEO_HOOKEAN}


def lame(young: float, poisson: float) -> tuple[float, float]:
    """(mu, lambda) of the 3D material; plane strain uses them unchanged."""
    if not young > 0:
        raise ValueError(f"Young's modulus must be > 0 Pa, got {young!r}")
    if not -1.0 < poisson < 0.5:
        raise ValueError(f"Poisson's ratio must lie in (-1, 0.5), got {poisson!r}")
    mu = young / (2.0 * (1.0 + poisson))
    lam = young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    return mu, lam


@nb.njit(cache=True, inline="always")
def _polar_2d(f00, f01, f10, f11):
    """Rotation of the 2D polar decomposition: (cos, sin, r = tr(R^T F))."""
    a = f00 + f11
    b = f10 - f01
    r = math.sqrt(a * a + b * b)
    if r == 0.0:
        return 1.0, 0.0, 0.0
    return a / r, b / r, r


@nb.njit(cache=True)
def energy_density(law, F, mu, lam):
    f00, f01, f10, f11 = F[0], F[1], F[2], F[3]
    if law == COROTATIONAL:
        c, s, r = _polar_2d(f00, f01, f10, f11)
        return mu * (f00 * f00 + f01 * f01 + f10 * f10 + f11 * f11 - 2.0 * r + 2.0) + 0.5 * lam * (r - 2.0) ** 2
    J = f00 * f11 - f01 * f10
    if J <= 0.0:
        return np.inf
    lnJ = math.log(J)
    return 0.5 * mu * (f00 * f00 + f01 * f01 + f10 * f10 + f11 * f11 - 2.0) - mu * lnJ + 0.5 * lam * lnJ * lnJ


@nb.njit(cache=True)
def stress_and_tangent(law, F, mu, lam, P, C):
    """Fill P (4,) and C (4, 4) for the flattened F; return J (<= 0 means inverted)."""
    f00, f01, f10, f11 = F[0], F[1], F[2], F[3]
    J = f00 * f11 - f01 * f10
    for i in range(4):
        for j in range(4):
            C[i, j] = 0.0
        C[i, i] = 2.0 * mu if law == COROTATIONAL else mu
    if law == COROTATIONAL:
        # P = 2 mu (F - R) + lam (r - 2) R;  dP/dF = 2 mu I + lam R(x)R + (lam (r - 2) - 2 mu)/r R'(x)R'
        c, s, r = _polar_2d(f00, f01, f10, f11)
        R0, R1, R2, R3 = c, -s, s, c
        D0, D1, D2, D3 = -s, -c, c, -s  # dR/dphi, and dphi/dF = D / r
        k = lam * (r - 2.0)
        P[0] = 2.0 * mu * (f00 - R0) + k * R0
        P[1] = 2.0 * mu * (f01 - R1) + k * R1
        P[2] = 2.0 * mu * (f10 - R2) + k * R2
        P[3] = 2.0 * mu * (f11 - R3) + k * R3
        g = (k - 2.0 * mu) / r if r > 0.0 else 0.0
        R = (R0, R1, R2, R3)
        D = (D0, D1, D2, D3)
        for i in range(4):
            for j in range(4):
                C[i, j] += lam * R[i] * R[j] + g * D[i] * D[j]
        return J
    # Neo-Hookean with H = cof(F) = dJ/dF:  P = mu F + (lam ln J - mu) H / J
    if J <= 0.0:
        return J
    lnJ = math.log(J)
    H = (f11, -f10, -f01, f00)
    a = (lam * lnJ - mu) / J
    b = (lam * (1.0 - lnJ) + mu) / (J * J)
    P[0] = mu * f00 + a * H[0]
    P[1] = mu * f01 + a * H[1]
    P[2] = mu * f10 + a * H[2]
    P[3] = mu * f11 + a * H[3]
    for i in range(4):
        for j in range(4):
            C[i, j] += b * H[i] * H[j]
    # dH/dF: dH0/dF11 = 1, dH1/dF10 = -1, dH2/dF01 = -1, dH3/dF00 = 1
    C[0, 3] += a
    C[3, 0] += a
    C[1, 2] -= a
    C[2, 1] -= a
    return J
