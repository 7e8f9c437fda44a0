"""Independent plain-numpy reference model in minimal coordinates (a check of ``dynamics``).

State y = [phi1, phi2, phi3, phi4, dphi1, dphi2, dphi3, dphi4] (rad, rad/s); time t is
phase-local, s. The equations are written by hand with Kane's (projection) method, not
by automatic differentiation of energies and not with constraints and multipliers:

* shackle theta(t) = theta0 + omega t (thetadd = 0), toe J1 = D u(theta) prescribed;
* absolute link angles psi = theta 1 + S phi with the constant sign matrix
  S = [[1,0,0,0], [1,-1,0,0], [1,-1,1,0], [1,-1,1,-1]], so psid = omega 1 + S phid and
  psidd = S phidd;
* J_{k+1} = J_k + s_k L_k u(psi_k) with s = (+1, -1, +1, -1), u(a) = (cos a, sin a);
  d J_{k+1} / d phi_l = sum_{j<=k} s_j L_j S_jl perp(u(psi_j)), perp(x, y) = (-y, x);
  the velocity-product acceleration (phidd = 0) is
  a0(J_{k+1}) = -D omega^2 u(theta) - sum_{j<=k} s_j L_j psid_j^2 u(psi_j);
* mass points m1..m3 at the midpoints of J1J2, J2J3, J3J4 turning at psid_1..3, the body
  m4 at J5 turning at psid_4 (phi_e = psi4 - phi5, phi5 constant); angular
  accelerations at phidd = 0 vanish;
* M = sum m_i Jv_i^T Jv_i + I_i Jw_i^T Jw_i,
  f = Q - sum m_i Jv_i^T a0_i, with Q from gravity, the finger load (force at J5,
  moment on the body), the joint springs -k_i (phi_i - rest_i) and dampers -c_i dphi_i.

Only the "linear" joint law is implemented. Also here: the thesis's fixed-step
fifth-order Runge-Kutta (eq 3-21) and a wrapper of ``scipy.integrate.solve_ivp``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from bxopt.params import Phase, Scenario

#: psi = theta + S @ phi (absolute link angles from the joint angles).
S = np.array([[1.0, 0.0, 0.0, 0.0],
              [1.0, -1.0, 0.0, 0.0],
              [1.0, -1.0, 1.0, 0.0],
              [1.0, -1.0, 1.0, -1.0]])
#: Direction signs of the links in the chain J1 -> J5.
SIGN = np.array([1.0, -1.0, 1.0, -1.0])
#: Mass points from joints: P = W @ [J1..J5] (midpoints of the three rods, then J5).
W = np.array([[0.5, 0.5, 0.0, 0.0, 0.0],
              [0.0, 0.5, 0.5, 0.0, 0.0],
              [0.0, 0.0, 0.5, 0.5, 0.0],
              [0.0, 0.0, 0.0, 0.0, 1.0]])
#: Strictly-lower cumulative sum: J_{k} = J1 + sum_{j<k} link_j, as C5 @ links (5 x 4).
C5 = np.tril(np.ones((5, 4)), -1)


class ReferenceModel:
    """Minimal-coordinate ODE M(phi, t) phidd = f(phi, phid, t) of one phase.

    Built from ``scenario`` and one of its ``phase``s; ``theta0`` is the shackle slope at
    the phase start, rad (default ``scenario.shackle.theta``). ``nfev`` counts ``rhs`` calls.
    """

    def __init__(self, scenario: Scenario, phase: Phase, theta0: float | None = None) -> None:
        if scenario.joints.law != "linear":
            raise NotImplementedError(f"reference model has only the linear joint law, not {scenario.joints.law!r}")
        b, j, f = scenario.bird, scenario.joints, phase.finger
        self.m = np.asarray(b.m, float)                 # kg
        self.I = np.asarray(b.I, float)                 # kg m^2
        self.L = np.asarray(b.L, float)                 # m
        self.phi5 = float(b.phi5)                       # rad
        self.k = np.asarray(j.k, float)                 # N m/rad
        self.c = np.asarray(j.damping, float)           # N m s/rad
        self.rest = np.asarray(j.rest, float)           # rad
        self.D = float(scenario.shackle.D)              # m
        self.theta0 = float(scenario.shackle.theta if theta0 is None else theta0)  # rad
        self.omega = float(phase.omega)                 # rad/s
        self.g = float(scenario.g)                      # m/s^2
        self.finger = f
        self.f_dir = np.array([math.cos(f.direction), math.sin(f.direction)])
        self.mtot = float(self.m.sum())
        self.nfev = 0
        # constant part of M: rotational inertia, S^T diag(I) S
        self._M_rot = S.T @ (self.I[:, None] * S)
        self._grav = np.array([0.0, -self.g])

    # ------------------------------------------------------------------ loads
    def finger_magnitude(self, t: float) -> float:
        """|F|(t) of the finger load, N (zero for profile "none")."""
        f = self.finger
        if f.profile == "half-sine":
            s = (t - f.start) / f.duration
            return f.peak * math.sin(math.pi * s) if 0.0 <= s <= 1.0 else 0.0
        if f.profile == "table":
            if f.times[0] <= t < f.times[-1]:
                return float(np.interp(t, f.times, f.values))
            return 0.0
        return 0.0

    def finger_load(self, t: float) -> tuple[np.ndarray, float]:
        """Finger force on J5 (N, shape (2,)) and its moment on the body, M = Fx dY - Fy dX (N m)."""
        F = self.finger_magnitude(t) * self.f_dir
        dX, dY = self.finger.lever
        return F, float(F[0] * dY - F[1] * dX)

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Times in (t0, t1) where the load is not smooth (s), for splitting integrations."""
        f = self.finger
        if f.profile == "half-sine":
            pts = [f.start, f.start + f.duration]
        elif f.profile == "table":
            pts = list(f.times)
        else:
            pts = []
        return sorted(p for p in pts if t0 < p < t1)

    # ------------------------------------------------------------------ kinematics
    def _kin(self, t: float, phi: np.ndarray, dphi: np.ndarray):
        """Mass-point Jacobians Jv (4, 2, 4), velocities v (4, 2), a0 (4, 2), psi, psid."""
        th = self.theta0 + self.omega * t
        psi = th + S @ phi
        psid = self.omega + S @ dphi
        cs, sn = np.cos(psi), np.sin(psi)
        sl = SIGN * self.L
        e = np.stack([sl * cs, sl * sn], axis=1)        # link vectors s_j L_j u(psi_j), (4, 2)
        ep = np.stack([-sl * sn, sl * cs], axis=1)      # their d/dpsi_j, s_j L_j perp(u_j)
        ct, st = math.cos(th), math.sin(th)
        # link Jacobians d(link_j)/d(phi_l) = ep_j S_jl -> (4, 2, 4); joints by cumulative sums
        Bl = ep[:, :, None] * S[:, None, :]
        WC = W @ C5                                     # mass points from links, (4, 4)
        Jv = np.einsum("ij,jkl->ikl", WC, Bl)
        v1 = self.D * self.omega * np.array([-st, ct])  # toe velocity from the shackle
        a1 = -self.D * self.omega ** 2 * np.array([ct, st])
        v = v1 + WC @ (ep * psid[:, None])
        a0 = a1 - WC @ (e * (psid ** 2)[:, None])
        J1 = self.D * np.array([ct, st])
        return Jv, v, a0, psi, psid, J1, e

    def _mf(self, t: float, y: np.ndarray):
        phi, dphi = y[:4], y[4:]
        Jv, v, a0, psi, psid, J1, e = self._kin(t, phi, dphi)
        m = self.m
        M = np.einsum("i,ikl,ikn->ln", m, Jv, Jv) + self._M_rot
        F, Mf = self.finger_load(t)
        Q = np.einsum("ikl,ik->l", Jv, m[:, None] * self._grav[None, :])
        Q = Q + Jv[3].T @ F + Mf * S[3] - self.k * (phi - self.rest) - self.c * dphi
        f = Q - np.einsum("i,ikl,ik->l", m, Jv, a0)
        return M, f, Jv, v, a0, psid, J1, e, F

    # ------------------------------------------------------------------ public API
    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt = [dphi, phidd] (rad/s, rad/s^2) at phase time t (s)."""
        self.nfev += 1
        y = np.asarray(y, float)
        M, f = self._mf(t, y)[:2]
        return np.concatenate([y[4:], np.linalg.solve(M, f)])

    def accelerations(self, t: float, y: np.ndarray) -> np.ndarray:
        """phidd, rad/s^2."""
        M, f = self._mf(t, np.asarray(y, float))[:2]
        return np.linalg.solve(M, f)

    def positions(self, t: float, y: np.ndarray) -> dict[str, np.ndarray | float]:
        """Joints "J1".."J5" as (x, y) in m, and "phi_e" and "theta" in rad."""
        y = np.asarray(y, float)
        th = self.theta0 + self.omega * t
        psi = th + S @ y[:4]
        J = [self.D * np.array([math.cos(th), math.sin(th)])]
        for j in range(4):
            J.append(J[-1] + SIGN[j] * self.L[j] * np.array([math.cos(psi[j]), math.sin(psi[j])]))
        out: dict[str, np.ndarray | float] = {f"J{i + 1}": J[i] for i in range(5)}
        out["phi_e"] = float(psi[3] - self.phi5)
        out["theta"] = th
        return out

    def shackle_force(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """Force of the shackle ON the toe, N, from the whole-bird momentum balance
        F_toe = sum m_i a_i - m_total g_vec - F_finger, g_vec = (0, -g)."""
        y = np.asarray(y, float)
        M, f, Jv, v, a0, psid, J1, e, F = self._mf(t, y)
        a = a0 + Jv @ np.linalg.solve(M, f)
        Ft = (self.m[:, None] * a).sum(axis=0) - self.mtot * self._grav - F
        return float(Ft[0]), float(Ft[1])

    def power(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """Input power P_in and dissipated power P_diss, W, so that d(T + V)/dt = P_in - P_diss.

        P_in = F_finger . V5 + M_finger psid4 + F_toe . dJ1/dt + tau_toe omega, where
        tau_toe = -k1 (phi1 - rest1) - c1 dphi1 is the toe joint's moment on the foot that
        the turning shackle carries; P_diss = sum c_i dphi_i^2.
        """
        y = np.asarray(y, float)
        M, f, Jv, v, a0, psid, J1, e, F = self._mf(t, y)
        Mf = self.finger_load(t)[1]
        Ft = np.array(self.shackle_force(t, y))
        th = self.theta0 + self.omega * t
        vJ1 = self.D * self.omega * np.array([-math.sin(th), math.cos(th)])
        tau_toe = -self.k[0] * (y[0] - self.rest[0]) - self.c[0] * y[4]
        P_in = float(F @ v[3] + Mf * psid[3] + Ft @ vJ1 + tau_toe * self.omega)
        return P_in, float(self.c @ y[4:] ** 2)

    def energy(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """Kinetic T and potential V (gravity + joint springs), J. T includes the
        shackle-driven motion (absolute velocities)."""
        y = np.asarray(y, float)
        phi = y[:4]
        Jv, v, a0, psi, psid, J1, e = self._kin(t, phi, y[4:])
        T = 0.5 * float(self.m @ (v ** 2).sum(axis=1)) + 0.5 * float(self.I @ psid ** 2)
        P = W @ (np.vstack([J1, J1 + np.cumsum(e, axis=0)]))
        V = self.g * float(self.m @ P[:, 1]) + 0.5 * float(self.k @ (phi - self.rest) ** 2)
        return T, V


def rk5_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray, hh: float,
             a1: np.ndarray | None = None) -> np.ndarray:
    """One step of length hh (s) of Butcher's fifth-order Runge-Kutta (thesis eq 3-21);
    ``a1`` = f(t, y) when already known."""
    if a1 is None:
        a1 = f(t, y)
    a2 = f(t + hh / 4, y + hh * a1 / 4)
    a3 = f(t + hh / 4, y + hh * a1 / 8 + hh * a2 / 8)
    a4 = f(t + hh / 2, y - hh * a2 / 2 + hh * a3)
    a5 = f(t + 3 * hh / 4, y + 3 * hh * a1 / 16 + 9 * hh * a4 / 16)
    a6 = f(t + hh, y + hh * (-3 * a1 + 2 * a2 + 12 * a3 - 12 * a4 + 8 * a5) / 7)
    return y + hh / 90 * (7 * a1 + 32 * a3 + 12 * a4 + 32 * a5 + 7 * a6)


def rk5_thesis(f: Callable[[float, np.ndarray], np.ndarray], t0: float, y0, t_end: float,
               h: float) -> tuple[np.ndarray, np.ndarray]:
    """Butcher's fifth-order Runge-Kutta with fixed step h (s), thesis eq (3-21).

    Returns (t, Y): the step grid t (shape (n,), t[0] = t0, t[-1] = t_end exactly; the
    last step is shortened) and the states Y (shape (n, len(y0))).
    """
    if h <= 0:
        raise ValueError(f"h must be > 0, got {h!r}")
    y = np.asarray(y0, float).copy()
    ts, ys = [float(t0)], [y.copy()]
    t = float(t0)
    tol = 1e-12 * max(1.0, abs(t_end))
    while t_end - t > tol:
        hh = min(h, t_end - t)
        y = rk5_step(f, t, y, hh)
        t = t_end if t_end - (t + hh) <= tol else t + hh
        ts.append(t)
        ys.append(y.copy())
    return np.array(ts), np.array(ys)


def solve_scipy(model: ReferenceModel, y0, t_eval, method: str = "DOP853", rtol: float = 1e-11,
                atol: float = 1e-12) -> np.ndarray:
    """Integrate ``model`` with ``scipy.integrate.solve_ivp`` from t_eval[0] (s) with y0
    and return the states at t_eval, shape (len(t_eval), 8). The span is split at the
    load's non-smooth points (``model.breakpoints``) so the error control never steps
    across a kink. Raises RuntimeError when scipy fails."""
    from scipy.integrate import solve_ivp  # scipy is a test/benchmark dependency only

    t_eval = np.asarray(t_eval, float)
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    edges = [t0, *model.breakpoints(t0, t1), t1]
    out = np.empty((len(t_eval), len(y0)))
    y = np.asarray(y0, float)
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (t_eval >= a) & (t_eval <= b)
        ts = t_eval[sel]
        extra = not (len(ts) and ts[-1] == b)
        if extra:
            ts = np.append(ts, b)               # the segment end is the next start
        r = solve_ivp(model.rhs, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=ts)
        if not r.success:
            raise RuntimeError(f"solve_ivp ({method}) failed on [{a:g}, {b:g}] s: {r.message}")
        out[sel] = r.y.T[:-1] if extra else r.y.T
        y = r.y[:, -1]
    return out
