"""Head swing (thesis section 4.6.1): the neck as a pseudo-rigid link driven by the body.

Model, eqs (4-2)-(4-4). In plan view (the horizontal XZ plane of SF-2a, where the
nomenclature defines beta_e and gamma) the head is a point mass at the end of a rigid link
of length l, pinned at the front of the body with a torsion spring k and a damper b acting
on the angle between link and body::

    J gamma'' + b (gamma' - beta_e') + k (gamma - beta_e) = 0                 (4-2)
    gamma(s) / beta_e(s) = (b s + k) / (J s^2 + b s + k)                      (4-3)
    k = E I / l                                                               (4-4)

gamma and beta_e are absolute angles (rad) of the link and of the body's major axis; at
rest the link lies along the major axis (spring rest angle 0).

Interpretation: (4-2) writes "m" for the leading coefficient. With k a torsion spring
(N m/rad) acting on an angle that coefficient must be a moment of inertia about the pin,
so bxopt uses J = m_head l^2 (kg m^2, a point head at the link end; the neck's own
inertia neglected). (4-2) also treats the pin as fixed: the pin's acceleration with the
body (centre path, beta_e'') is neglected, as in the thesis.

Parameters and their provenance (Table A-1: "Finger properties"):
  E = 6.1 MPa                Table A-1, Young's modulus of the rubber finger.
  semi-axes 12 / 8.45 mm     Table A-1, elliptic cross-section of the finger.
  I = pi a b^3 / 4           interpretation: area moment of the ellipse about its major
                             axis (bending across the 8.45 mm minor semi-axis b), the
                             compliant direction (the finger is "flexible on the XY plane"
                             and stiffer the other way); = 5.686e-9 m^4. The other axis,
                             pi a^3 b / 4 = 1.147e-8 m^4, would double k.
  l = 76.2 mm                section 4.6.1 ("3-inch" beam) and Table A-1's length.
  k = E I / l = 0.4552 N m/rad   (4-4), [Howell, 2001] small-length flexural pivot.
  m_head = 0.05 kg           assumed: the thesis gives no head mass; about 3 % of the
                             medium bird's 1.6 kg body, a broiler head's order of magnitude.
                             Replace with a measured value. J = 2.903e-4 kg m^2.
  zeta = 0.130               Appendix A (A-1) recomputed from its own data (erratum 7;
                             printed 0.17): "properties similar to the rubber finger" read
                             as the same damping ratio, the dimensionless property the
                             experiment gives. b = 2 zeta sqrt(k J) = 2.99e-3 N m s/rad.
Table A-1's finger mass 0.0243 kg is rho pi a b l (1000 kg/m^3, 76.2 mm) and its
"Inertia 1.046 kg-mm^2" is m (a^2 + b^2) / 5, a mass moment about the finger's long
axis; neither is the head's inertia, so neither is used here.

Integration: the sampled input is linearly interpolated, so on each interval beta_e is
affine and (4-2) is a linear ODE with an affine input; it is advanced exactly by the matrix
exponential of the augmented system [gamma, gamma', beta_e, beta_e'] (first-order hold),
error at rounding level (~1e-13), no step-size control needed. numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..checks import check_range, check_series
from ..damping import THESIS_N, THESIS_X1, THESIS_XN, damping_ratio, log_decrement
from ..errors import InputError

#: Table A-1, finger properties (SI).
FINGER_E = 6.1e6               # Young's modulus, Pa
FINGER_SEMI_MAJOR = 12.0e-3    # major semi-axis of the elliptic section, m
FINGER_SEMI_MINOR = 8.45e-3    # minor semi-axis, m
FINGER_LENGTH = 76.2e-3        # m (3 in)
FINGER_MASS = 0.0243           # kg (= rho pi a b L with rho = 1000 kg/m^3)
FINGER_INERTIA = 1.046e-6      # kg m^2 (= m (a^2 + b^2) / 5); not used
#: Area moment about the major axis (bending across the minor semi-axis), m^4.
FINGER_I = math.pi * FINGER_SEMI_MAJOR * FINGER_SEMI_MINOR**3 / 4.0
#: Neck length, section 4.6.1 "3-inch" beam, m.
NECK_LENGTH = 0.0762
#: Assumed head mass, kg (no thesis value; see the module docstring).
HEAD_MASS = 0.05
#: Damping ratio of the finger, Appendix A (A-1) with erratum 7 (0.130, printed 0.17).
FINGER_ZETA = damping_ratio(log_decrement(THESIS_X1, THESIS_XN, THESIS_N))


def neck_stiffness(l: float = NECK_LENGTH, E: float = FINGER_E, I: float = FINGER_I) -> float:
    """k = E I / l (4-4), N m/rad; l in m, E in Pa, I in m^4."""
    return E * I / l


@dataclass(frozen=True)
class Neck:
    """Pseudo-rigid neck of (4-2): head mass on a pinned link with spring and damper.

    m_head: head mass, kg (> 0; default assumed 0.05 kg). l: link length, m (> 0; default
    76.2 mm). k: torsion spring, N m/rad (> 0); None gives E I / l of Table A-1 for this l.
    b: damper, N m s/rad (>= 0); None gives 2 zeta sqrt(k J) with Appendix A's zeta = 0.130.
    J = m_head l^2 (kg m^2) is the coefficient written "m" in (4-2).
    """

    m_head: float = HEAD_MASS
    l: float = NECK_LENGTH
    k: float | None = None
    b: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "m_head", check_range("neck.m_head", self.m_head, 0.0, lo_open=True))
        set_(self, "l", check_range("neck.l", self.l, 0.0, lo_open=True))
        k = neck_stiffness(self.l) if self.k is None else self.k
        set_(self, "k", check_range("neck.k", k, 0.0, lo_open=True))
        b = 2.0 * FINGER_ZETA * math.sqrt(self.k * self.J) if self.b is None else self.b
        set_(self, "b", check_range("neck.b", b, 0.0))

    @classmethod
    def from_table_a1(cls, m_head: float = HEAD_MASS, l: float = NECK_LENGTH,
                      zeta: float = FINGER_ZETA) -> Neck:
        """Neck of length l (m) with Table A-1's E and section (k = E I / l) and damping ratio zeta."""
        zeta = check_range("neck.zeta", zeta, 0.0)
        m_head = check_range("neck.m_head", m_head, 0.0, lo_open=True)
        l = check_range("neck.l", l, 0.0, lo_open=True)
        k = neck_stiffness(l)
        return cls(m_head=m_head, l=l, k=k, b=2.0 * zeta * math.sqrt(k * m_head * l * l))

    @property
    def J(self) -> float:
        """Moment of inertia of the head about the pin, m_head l^2, kg m^2."""
        return self.m_head * self.l**2

    @property
    def omega_n(self) -> float:
        """Undamped natural frequency sqrt(k / J), rad/s."""
        return math.sqrt(self.k / self.J)

    @property
    def zeta(self) -> float:
        """Damping ratio b / (2 sqrt(k J))."""
        return self.b / (2.0 * math.sqrt(self.k * self.J))


def transfer(s: complex | np.ndarray, neck: Neck) -> complex | np.ndarray:
    """gamma / beta_e = (b s + k) / (J s^2 + b s + k) (4-3) at the complex frequency s, 1/s."""
    s = np.asarray(s, dtype=complex)
    out = (neck.b * s + neck.k) / (neck.J * s * s + neck.b * s + neck.k)
    return complex(out) if out.ndim == 0 else out


def _expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack (..., n, n): scaling and squaring with Taylor degree 18."""
    norm = float(np.max(np.sum(np.abs(A), axis=-2))) if A.size else 0.0
    sq = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = A / 2.0**sq
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    E = eye.copy()
    term = eye.copy()
    for j in range(1, 19):
        term = term @ X / j
        E = E + term
    for _ in range(sq):
        E = E @ E
    return E


@lru_cache(maxsize=64)
def _transition(kJ: float, bJ: float, steps: tuple[float, ...]) -> np.ndarray:
    """exp(M h) for each step h of the head's augmented system [gamma, gamma', beta, beta']
    with the input beta linear in between (read-only: shared by the cache)."""
    M = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-kJ, -bJ, kJ, bJ],
                  [0.0, 0.0, 0.0, 1.0],
                  [0.0, 0.0, 0.0, 0.0]])
    out = _expm(M[None, :, :] * np.asarray(steps)[:, None, None])
    out.flags.writeable = False
    return out


def _check_series(t, beta_e) -> tuple[np.ndarray, np.ndarray]:
    return check_series(t, beta_e, "beta_e", min_n=2)


def head_response(t: np.ndarray, beta_e: np.ndarray, neck: Neck, gamma0: float | None = None,
                  dgamma0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate (4-2) for a sampled body orientation; returns (gamma, gamma') at t (rad, rad/s).

    t: strictly increasing times, s; beta_e: body orientation at t, rad (linearly
    interpolated in between). gamma0, dgamma0: initial head angle (rad) and rate (rad/s);
    None means the neck starts relaxed and moving with the body: gamma0 = beta_e[0],
    dgamma0 = the input's slope on the first interval. Exact for the interpolated input.
    """
    if not isinstance(neck, Neck):
        raise InputError("neck", f"must be a bxopt.model.head.Neck, got {type(neck).__name__}")
    tt, bb = _check_series(t, beta_e)
    h = np.diff(tt)
    slope = np.diff(bb) / h
    g0 = bb[0] if gamma0 is None else check_range("gamma0", gamma0)
    v0 = slope[0] if dgamma0 is None else check_range("dgamma0", dgamma0)
    return response_recurrence(h, bb, slope, neck.k / neck.J, neck.b / neck.J, float(g0), float(v0))


def response_recurrence(h: np.ndarray, bb: np.ndarray, slope: np.ndarray, kJ: float, bJ: float, g0: float,
                        v0: float, linrec=None) -> tuple[np.ndarray, np.ndarray]:
    """The exact recurrence of ``head_response`` for validated steps h, samples bb and
    their slopes (no checks: also called by ``bxopt.simulate`` on its own grid).
    ``linrec``: a compiled kernel of the 2-state recurrence (``bxopt.backends.compiled``'s
    ``util().linrec2``, which ``simulate`` passes), else the same loop in Python."""
    # one transition matrix per distinct step (steps equal to 1e-12 relative share one:
    # a uniform grid's steps differ in their last bits; the error is ~1e-12 of Phi - I);
    # the matrices of a step set are cached (a batch reuses its output grid)
    hmax = h.max()
    hu, inv = np.unique(np.round(h / hmax, 12), return_inverse=True)
    P = _transition(kJ, bJ, tuple((hu * hmax).tolist()))                    # (U, 4, 4)
    a11, a12, a21, a22 = P[inv, 0, 0], P[inv, 0, 1], P[inv, 1, 0], P[inv, 1, 1]
    b0 = bb[:-1]
    u0 = P[inv, 0, 2] * b0 + P[inv, 0, 3] * slope
    u1 = P[inv, 1, 2] * b0 + P[inv, 1, 3] * slope
    if linrec is not None:        # the same recurrence, compiled (bxopt/backends/csrc/util.c)
        return linrec(a11, a12, a21, a22, u0, u1, g0, v0)
    a11, a12, a21, a22, u0, u1 = (x.tolist() for x in (a11, a12, a21, a22, u0, u1))
    gam = [g0]
    dgam = [v0]
    g, v = g0, v0
    for i in range(h.size):
        g, v = a11[i] * g + a12[i] * v + u0[i], a21[i] * g + a22[i] * v + u1[i]
        gam.append(g)
        dgam.append(v)
    return np.array(gam), np.array(dgam)


def step_response_closed_form(t: np.ndarray, neck: Neck) -> tuple[np.ndarray, np.ndarray]:
    """Response of (4-3) to a unit step of beta_e at t = 0 from rest: (gamma, gamma').

    gamma = 1 - g'(t) and gamma' = 2 sigma g' + wn^2 g for t >= 0 (0 before), where
    g = L^-1[1 / (s^2 + 2 sigma s + wn^2)] with sigma = b / (2 J), wn^2 = k / J:
    underdamped g = e^(-sigma t) sin(wd t) / wd, critical g = t e^(-wn t), overdamped
    g = e^(-sigma t) sinh(mu t) / mu (wd, mu = sqrt(|wn^2 - sigma^2|)). The b s term makes
    gamma' jump to b / J at t = 0+. t in s; returns rad (per rad of step) and rad/s.
    """
    if not isinstance(neck, Neck):
        raise InputError("neck", f"must be a bxopt.model.head.Neck, got {type(neck).__name__}")
    tt = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(tt)):
        raise InputError("t", "must be finite")
    tp = np.maximum(tt, 0.0)
    sigma = neck.b / (2.0 * neck.J)
    wn2 = neck.k / neck.J
    disc = wn2 - sigma * sigma
    w = math.sqrt(abs(disc))
    if disc > 0:                                           # underdamped (sinc form is exact at w -> 0)
        ex = np.exp(-sigma * tp)
        S = ex * tp * np.sinc(w * tp / math.pi)            # e^(-sigma t) sin(w t) / w
        C = ex * np.cos(w * tp)
    elif disc == 0:                                        # critical
        ex = np.exp(-sigma * tp)
        S, C = ex * tp, ex
    else:                                                  # overdamped, overflow-safe
        e1 = np.exp((w - sigma) * tp)
        e2 = np.exp(-(w + sigma) * tp)
        small = w * tp < 1e-4
        S = np.where(small, np.exp(-sigma * tp) * tp * (1.0 + (w * tp) ** 2 / 6.0),
                     (e1 - e2) / (2.0 * w))
        C = 0.5 * (e1 + e2)
    dg = C - sigma * S                                     # g'
    gamma = 1.0 - dg
    dgamma = 2.0 * sigma * dg + wn2 * S
    before = tt < 0
    return np.where(before, 0.0, gamma), np.where(before, 0.0, dgamma)


def head_position(centre: np.ndarray, beta_e: float | np.ndarray, gamma: float | np.ndarray, a: float,
                  l_neck: float = NECK_LENGTH) -> np.ndarray:
    """Head point in the global frame (plan view), m.

    head = centre + a u(beta_e) + l_neck u(gamma), u(x) = (cos x, sin x): the neck's pin
    sits at the front of the body, a (m; the body's major semi-axis, e.g. ``Bird.a``) from
    the centre along the major axis at orientation beta_e (rad); the link of length l_neck
    (m) points along the absolute angle gamma (rad) from :func:`head_response`.
    centre: (..., 2) plan coordinates (x, z), or (..., 3) global (x, y, z), for which the
    plan is the horizontal XZ plane (Y vertical, Fig. 2-2), angles are measured from +X
    towards +Z and y is kept (the head at the centre's height). beta_e and gamma broadcast
    against centre[..., 0]. Returns an array shaped like the broadcast centre.
    """
    c = np.asarray(centre, dtype=float)
    if c.ndim < 1 or c.shape[-1] not in (2, 3):
        raise InputError("centre", f"must have a last axis of 2 (x, z) or 3 (x, y, z), got shape {c.shape}")
    a = check_range("a", a, 0.0)
    l_neck = check_range("l_neck", l_neck, 0.0, lo_open=True)
    be = np.asarray(beta_e, dtype=float)
    ga = np.asarray(gamma, dtype=float)
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(be)) and np.all(np.isfinite(ga))):
        raise InputError("head_position", "centre, beta_e and gamma must be finite")
    return head_point(c, be, ga, a, l_neck)


def head_point(c: np.ndarray, be: np.ndarray, ga: np.ndarray, a: float, l_neck: float) -> np.ndarray:
    """``head_position`` without its input checks (validated arrays; ``simulate`` calls it
    on its own channels): the one formula of the head point."""
    ix, iz = (0, 1) if c.shape[-1] == 2 else (0, 2)
    px = c[..., ix] + a * np.cos(be) + l_neck * np.cos(ga)
    pz = c[..., iz] + a * np.sin(be) + l_neck * np.sin(ga)
    shape = np.broadcast_shapes(c.shape[:-1], be.shape, ga.shape)
    out = np.empty(shape + (c.shape[-1],))
    out[..., ix] = px
    out[..., iz] = pz
    if c.shape[-1] == 3:
        out[..., 1] = np.broadcast_to(c[..., 1], shape)
    return out
