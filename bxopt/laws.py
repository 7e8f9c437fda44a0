"""Registries of named model variants: joint spring laws, finger profiles, shackle motion.

Each entry builds CasADi expressions from symbols, so every numeric value stays a
parameter of the built model. The CLI and scenario files use the same names.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

# --------------------------------------------------------------------------- joints


def linear_potential(i: int, phi, k, rest, blend):
    """V_i = k_i (phi_i - phi_i0)^2 / 2, J."""
    return 0.5 * k * (phi - rest) ** 2


#: The thesis's fits (3-22a,b) for hock (joint 2) and knee (joint 3): equilibrium angle
#: (rad) and the two branches as polynomials in the deflection d = phi - phi_eq,
#: coefficients highest power first. Interpretation (stated): the printed k(phi) is the
#: joint's resisting moment M(d) in N m at deflection d in rad. Read this way the
#: branches nearly meet at d = 0 (hock -0.09 vs 0.17 N m, knee -0.32 vs 0.89 N m);
#: read as stiffness against angle they give 0.943 vs 37.16 N m/rad at 1.396 rad.
THESIS_FITS = {
    1: (1.396, (0.74, -0.09), (26.5, 0.17)),
    2: (2.094, (38.5, -0.32), (-240.0, 97.0, 0.89)),
}


def _poly_integral(coeffs, d):
    """Integral from 0 to d of the polynomial with the given coefficients (highest first)."""
    n = len(coeffs)
    return sum(c * d ** (n - j) / (n - j) for j, c in enumerate(coeffs))


def thesis_potential(i: int, phi, k, rest, blend):
    """Hock and knee from (3-22a,b), joined smoothly; toe and hip linear in k1, k4.

    The potential of each branch is the integral of its moment; the two potentials are
    blended with a logistic weight s(d / blend), so V is smooth and the moment -dV/dphi
    follows each printed branch away from the equilibrium (beyond a few ``blend``).
    """
    if i not in THESIS_FITS:
        return linear_potential(i, phi, k, rest, blend)
    eq, lo, hi = THESIS_FITS[i]
    d = phi - eq
    w = 0.5 * (1 + ca.tanh(d / (2 * blend)))  # logistic sigma(d / blend)
    return (1 - w) * _poly_integral(lo, d) + w * _poly_integral(hi, d)


#: (3-22a,b) read literally: the joint's stiffness in N m/rad (Table 3-5's unit) as a
#: polynomial in the joint angle phi itself (rad), the branch chosen by phi against the
#: fit's equilibrium angle; coefficients highest power first.
THESIS_STIFFNESS = {
    1: (1.396, (0.74, -0.09), (26.5, 0.17)),
    2: (2.094, (38.5, -0.32), (-240.0, 97.0, 0.89)),
}


def _k_times_deflection_integral(coeffs, rest, u):
    """Integral of k(v) (v - rest) dv from 0 to u, k the polynomial (highest power first)."""
    n = len(coeffs) - 1
    out = 0
    for j, c in enumerate(coeffs):
        p = n - j                       # power of v in this term
        out += c * (u ** (p + 2) / (p + 2) - rest * u ** (p + 1) / (p + 1))
    return out


def thesis_stiffness_potential(i: int, phi, k, rest, blend):
    """Hock and knee: the moment -k(phi) (phi - rest) with k(phi) of (3-22a,b) read
    literally as a stiffness (N m/rad) in the joint angle; toe and hip linear in k1, k4.

    Each branch's potential is the integral of its moment from the fit's equilibrium
    angle (both vanish there to first order), blended with a logistic weight of width
    ``blend`` like the ``thesis`` law, so V is smooth and energy-exact. With the rest
    angles at the equilibria (the default reading) the moment is continuous at the
    branch change; at the F-1 angles k = 0.66 (hock) and 36.8 (knee) N m/rad.
    """
    if i not in THESIS_STIFFNESS:
        return linear_potential(i, phi, k, rest, blend)
    eq, lo, hi = THESIS_STIFFNESS[i]
    w = 0.5 * (1 + ca.tanh((phi - eq) / (2 * blend)))

    def branch(c):
        return _k_times_deflection_integral(c, rest, phi) - _k_times_deflection_integral(c, rest, eq)

    return (1 - w) * branch(lo) + w * branch(hi)


JOINT_LAWS: dict[str, Callable] = {
    "linear": linear_potential,
    "thesis": thesis_potential,                       # (3-22) as a moment against the deflection
    "thesis-stiffness": thesis_stiffness_potential,   # (3-22) as a stiffness in N m/rad against the angle
}

# --------------------------------------------------------------------------- fingers


def half_sine(t, peak, start, duration):
    """|F|(t) = peak sin(pi (t - start) / duration) on [start, start + duration], else 0, N."""
    s = (t - start) / duration
    return ca.if_else(ca.logic_and(s >= 0, s <= 1), peak * ca.sin(ca.pi * s), 0)


def table(t, times, values):
    """Piecewise-linear |F|(t) through (times, values), zero outside, N."""
    out = 0
    for j in range(len(times) - 1):
        t0, t1, f0, f1 = times[j], times[j + 1], values[j], values[j + 1]
        inside = ca.logic_and(t >= t0, t < t1)
        out += ca.if_else(inside, f0 + (f1 - f0) * (t - t0) / (t1 - t0), 0)
    return out


#: Profile names; "none" is built as a half-sine of zero peak so F1 and SF2b phases
#: share one built model.
FINGER_PROFILES = ("none", "half-sine", "table")

# --------------------------------------------------------------------------- shackle


def constant_rate(t, theta0, omega):
    """theta(t) = theta0 + omega t, rad (F1: omega = 0)."""
    return theta0 + omega * t


SHACKLE_LAWS: dict[str, Callable] = {"constant-rate": constant_rate}
