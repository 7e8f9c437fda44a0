"""Registries of named model variants: joint spring laws, finger profiles, shackle motion.

Each entry builds CasADi expressions from symbols, so every numeric value stays a
parameter of the built model. The CLI and scenario files use the same names.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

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


def raised_cosine(t, peak, start, duration):
    """|F|(t) = peak sin^2(pi (t - start) / duration) = peak (1 - cos(2 pi s)) / 2 on the
    pulse, else 0, N: value and first derivative continuous at both edges, so the force
    at any sample is differentiable in peak, start and duration (the half-sine's slope
    jumps at its edges)."""
    s = (t - start) / duration
    return ca.if_else(ca.logic_and(s >= 0, s <= 1), peak * ca.sin(ca.pi * s) ** 2, 0)


#: Pulses given by (peak, start, duration): name -> |F|(t, peak, start, duration).
FINGER_PULSES: dict[str, Callable] = {"half-sine": half_sine, "raised-cosine": raised_cosine}

#: Profile names; "none" is built as a half-sine of zero peak so F1 and SF2b phases
#: share one built model.
FINGER_PROFILES = ("none", *FINGER_PULSES, "table")

# --------------------------------------------------------------------------- shackle


def constant_rate(t, P):
    """theta(t) = theta0 + omega t, rad (F1: omega = 0). The legacy law of a phase given
    by ``omega`` alone, and the realization of the "constant-rate" motion law: its rate
    steps from 0 to omega at the start and back at the stop (infinite acceleration; the
    simulator applies each step as a plastic impact on the bird)."""
    return P.theta0 + P.omega * t


def constant_rate_rate(t, P):
    """d theta / dt of ``constant_rate``, rad/s."""
    return P.omega


@dataclass(frozen=True)
class MotionLaw:
    """A rest-to-rest law of the pallet angle: theta(t) = theta0 + travel f(tau),
    tau = t / t_motion on [0, 1] (tau = 1 during the dwell), f(0) = 0, f(1) = 1.

    profile: (tau, coeffs) -> f (CasADi SX or numbers through a CasADi Function).
    finite_acceleration: f'(0) = f'(1) = 0 and f'' bounded (False: a velocity step).
    n_coeffs: number of shape coefficients (None: any number, the servo's).
    """

    name: str
    profile: Callable
    finite_acceleration: bool
    doc: str
    n_coeffs: int | None = 0


def _piecewise_trig(pieces):
    """Normalized displacement of a law given by its acceleration a = A (c0 + c1 sin(k u)
    + c2 cos(k u)), u = tau - x0, on pieces (x0, x1, c0, c1, c2, k): integrated in closed
    form, A and the constants of integration from v(0) = s(0) = 0, continuity, s(1) = 1."""
    def seg(x0, c0, c1, c2, k, u, v0, s0):
        v = v0 + c0 * u
        s = s0 + v0 * u + c0 * u ** 2 / 2
        if k:
            v = v + c1 * (1 - _cos(k * u)) / k + c2 * _sin(k * u) / k
            s = s + c1 * (u - _sin(k * u) / k) / k + c2 * (1 - _cos(k * u)) / k ** 2
        return v, s

    consts, v0, s0 = [], 0.0, 0.0
    for x0, x1, c0, c1, c2, k in pieces:
        consts.append((v0, s0))
        v0, s0 = seg(x0, c0, c1, c2, k, x1 - x0, v0, s0)
    A = 1.0 / s0                                  # s is linear in A

    def f(tau, coeffs=()):
        out = None
        for (x0, x1, c0, c1, c2, k), (va, sa) in reversed(list(zip(pieces, consts))):
            _, s = seg(x0, c0, c1, c2, k, tau - x0, va, sa)
            out = A * s if out is None else ca.if_else(tau < x1, A * s, out)
        return out

    f.peak_acceleration = A
    return f


def _sin(x):
    return ca.sin(x) if isinstance(x, (ca.SX, ca.MX, ca.DM)) else math.sin(x)


def _cos(x):
    return ca.cos(x) if isinstance(x, (ca.SX, ca.MX, ca.DM)) else math.cos(x)


_Q = 4 * math.pi                                  # an eighth of the motion is a quarter wave
#: Modified trapezoid (Norton, Cam Design): sine ramps of the acceleration over 1/8 of the
#: motion, constant acceleration over 1/4, peak acceleration 4.888 travel / t_motion^2.
modified_trapezoid = _piecewise_trig([(0.0, 1 / 8, 0, 1, 0, _Q), (1 / 8, 3 / 8, 1, 0, 0, 0.0),
                                      (3 / 8, 5 / 8, 0, 0, 1, _Q), (5 / 8, 7 / 8, -1, 0, 0, 0.0),
                                      (7 / 8, 1.0, 0, 0, -1, _Q)])
#: Modified sine (Norton): quarter waves over the first and last eighths joined by a
#: sine of a third of the frequency; peak acceleration 5.528 travel / t_motion^2.
modified_sine = _piecewise_trig([(0.0, 1 / 8, 0, 1, 0, _Q), (1 / 8, 7 / 8, 0, 0, 1, _Q / 3),
                                 (7 / 8, 1.0, 0, 0, -1, _Q)])


def cycloidal(tau, coeffs=()):
    """f = tau - sin(2 pi tau) / (2 pi): peak acceleration 2 pi travel / t_motion^2."""
    return tau - _sin(2 * math.pi * tau) / (2 * math.pi)


def poly345(tau, coeffs=()):
    """f = 10 tau^3 - 15 tau^4 + 6 tau^5: peak acceleration 5.774 travel / t_motion^2."""
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def linear(tau, coeffs=()):
    """f = tau (the constant rate)."""
    return tau


def servo(tau, coeffs=()):
    """A one-segment spline in Bernstein (Bezier) form of degree n = 5 + len(coeffs) with
    control points [0, 0, 0, c_1 .. c_m, 1, 1, 1]: rest to rest with zero acceleration at
    both ends for any coefficients; without coefficients it is the 3-4-5 polynomial."""
    b = [0.0, 0.0, 0.0, *coeffs, 1.0, 1.0, 1.0]
    n = len(b) - 1
    return sum(b[k] * math.comb(n, k) * tau ** k * (1 - tau) ** (n - k) for k in range(3, n + 1))


MOTION_LAWS: dict[str, MotionLaw] = {law.name: law for law in (
    MotionLaw("constant-rate", linear, False, "constant rate travel / t_motion: starts and stops with a "
              "velocity step (infinite acceleration), applied as a plastic impact on the bird at each end"),
    MotionLaw("cycloidal", cycloidal, True, "cycloidal: sine acceleration, zero acceleration at both ends"),
    MotionLaw("modified-trapezoid", modified_trapezoid, True, "modified trapezoid: sine-ramped constant "
              "acceleration, the lowest peak acceleration of the common cam laws"),
    MotionLaw("modified-sine", modified_sine, True, "modified sine: low peak velocity and acceleration"),
    MotionLaw("3-4-5", poly345, True, "3-4-5 polynomial: zero acceleration at both ends"),
    MotionLaw("servo", servo, True, "servo profile: Bezier spline, control points [0, 0, 0, c..., 1, 1, 1]",
              n_coeffs=None),
)}


def motion_angle(name: str, n_coeffs: int):
    """The builder theta(t, P) of a finite-acceleration motion law for the model: p holds
    theta0, travel (rad), t_motion (s), hold (0 while moving, 1 in the dwell) and the
    coefficients mc0.. ; tau = (1 - hold) t / t_motion + hold."""
    law = MOTION_LAWS[name]

    def theta(t, P):
        tau = (1 - P.hold) * t / P.t_motion + P.hold
        return P.theta0 + P.travel * law.profile(tau, [P[f"mc{j}"] for j in range(n_coeffs)])
    return theta


def motion_param_names(law: str, n_coeffs: int) -> tuple[str, ...]:
    """The p entries a model of shackle law ``law`` adds (none for the constant rate)."""
    if law == "constant-rate":
        return ()
    return ("travel", "t_motion", "hold") + tuple(f"mc{j}" for j in range(n_coeffs))


def shackle_angle(law: str, n_coeffs: int, t, P):
    """theta(t), rad, of the model's shackle law (``ModelSpec.shackle_law``)."""
    if law == "constant-rate":
        return constant_rate(t, P)
    return motion_angle(law, n_coeffs)(t, P)


def shackle_rate(law: str, n_coeffs: int, t, s, P):
    """d theta / dt, rad/s (t = t_off + T s): omega itself for the constant rate, else by AD."""
    if law == "constant-rate":
        return constant_rate_rate(t, P)
    return ca.jacobian(shackle_angle(law, n_coeffs, t, P), s) / P.T


#: Names of the shackle laws of a model spec: the constant rate and the motion laws.
SHACKLE_LAWS: tuple[str, ...] = tuple(MOTION_LAWS)
