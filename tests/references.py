"""Closed-form references for the rod tests, computed here from ``scipy.special``."""

from __future__ import annotations

import numpy as np
from scipy import optimize, special


def elastica_tip(force: float, angle: float, bending_stiffness: float, length: float):
    """Tip of a clamped elastica under a dead tip force, first (monotone) mode.

    The base tangent is +z and the tube bends in the xz-plane. The force has magnitude
    ``force`` [N] and direction (sin angle, cos angle) in (x, z): angle = pi/2 is the
    perpendicular (Bisshopp-Drucker) case, angle = pi pure compression.

    With theta the tangent angle from +z and chi = theta - angle + pi, the first integral
    theta'^2 = (4 P / EI) (k^2 - sin^2(chi / 2)) and sin(chi / 2) = k sin(omega) give
    (Bisshopp & Drucker, Q. Appl. Math. 3, 1945; Timoshenko & Gere, Theory of Elastic
    Stability, 2nd ed., sec. 2.7):

        lambda L = K(k) - F(omega_0, k),  lambda = sqrt(P / EI),  sin(omega_0) = sin(chi_0/2) / k
        along -F:  (2 [E(k) - E(omega_0, k)] - [K(k) - F(omega_0, k)]) / lambda
        across:    2 k cos(omega_0) / lambda
        theta(L) = 2 arcsin(k) + angle - pi

    Returns
    -------
    tip : ndarray, shape (2,)
        (x, z) of the tip [m].
    theta : float
        Tangent angle at the tip from +z [rad].
    """
    lam = np.sqrt(force / bending_stiffness)
    k_low = np.sin((np.pi - angle) / 2.0)

    # The root is found for k (k^2 <= 1/2) or for the complementary parameter p = 1 - k^2 on a
    # log scale (p <= 1/2): under large loads (lambda L ~ 20, a 0.4 N lateral force on the
    # default tube) k is within 1e-17 of 1, which k itself cannot resolve; K = ellipkm1(p) can,
    # and the incomplete integrals at omega_0 < pi/2 are smooth in m up to m = 1.
    def mismatch(k: float, p: float) -> float:
        omega0 = np.arcsin(np.clip(k_low / k, -1.0, 1.0))
        return special.ellipkm1(p) - special.ellipkinc(omega0, k * k) - lam * length

    middle = np.sqrt(0.5)
    if mismatch(middle, 0.5) >= 0.0:
        k = optimize.brentq(
            lambda k: mismatch(k, 1.0 - k * k),
            k_low * (1.0 + 1e-15) + 1e-300,
            middle,
            xtol=1e-16,
            rtol=1e-15,
        )
        p = 1.0 - k * k
    else:
        log_p = optimize.brentq(
            lambda q: mismatch(np.sqrt(-np.expm1(q)), np.exp(q)),
            np.log(1e-300),
            np.log(0.5),
            xtol=1e-15,
            rtol=1e-15,
        )
        p = np.exp(log_p)
        k = np.sqrt(-np.expm1(log_p))
    m = k * k
    omega0 = np.arcsin(np.clip(k_low / k, -1.0, 1.0))
    incomplete_f = special.ellipkm1(p) - special.ellipkinc(omega0, m)
    incomplete_e = special.ellipe(m) - special.ellipeinc(omega0, m)
    along = (2.0 * incomplete_e - incomplete_f) / lam
    across = 2.0 * k * np.cos(omega0) / lam
    opposite = -np.array([np.sin(angle), np.cos(angle)])  # unit vector along -F in (x, z)
    normal = np.array([opposite[1], -opposite[0]])  # opposite turned by +90 deg (theta sense)
    tip = along * opposite + across * normal
    return tip, 2.0 * np.arcsin(k) + angle - np.pi


def cantilever_linear(
    s: np.ndarray, a: float, force: float, bending_stiffness: float
) -> np.ndarray:
    """Small-deflection lateral displacement of a cantilever with a point force at s = a.

    v(s) = P s^2 (3 a - s) / (6 EI) for s <= a and P a^2 (3 s - a) / (6 EI) beyond
    (Euler-Bernoulli beam theory).
    """
    s = np.asarray(s, dtype=float)
    inner = force * s**2 * (3.0 * a - s) / (6.0 * bending_stiffness)
    outer = force * a**2 * (3.0 * s - a) / (6.0 * bending_stiffness)
    return np.where(s <= a, inner, outer)


def rotation_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about z, shape (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
