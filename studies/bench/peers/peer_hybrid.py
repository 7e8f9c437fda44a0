"""A plain-numpy peer of bxopt's hybrid run F1 -> SF2a -> SF2b (rigid contact), for scipy.

Command (from the repository root)::

    python -m studies.bench.peers.peer_hybrid [--scenario TOML] [--rounds 3]

It checks the peer against ``bxopt.simulate`` at tight tolerances and times one peer run
per scipy method (LSODA, DOP853, Radau) at rtol 1e-8, and the thesis's fixed-step RK5 on the
same peer (``run_peer_rk5``, h = 0.4 ms).

The formulation is written by hand here (no CasADi, no automatic or finite differences)
and is independent of ``bxopt.model.side``: bxopt differentiates energies of a 9-coordinate
DAE with 5 or 7 constraints, the peer works in the joint angles with only the contact
constraints left. The right-hand sides use small numpy arrays and solve their 4 x 4
(symmetric positive definite) and 6 x 6 (KKT) systems by LAPACK's dposv / dgesv through
``scipy.linalg.lapack`` (under 1 us a call here, against 4-5 us for ``np.linalg.solve``,
whose checks and wrapping dominate at this size).

Side plane (F1, SF2b): ``SidePlane`` (extends ``studies.bench.peers.reference.ReferenceModel``, whose
parameters, finger load and free-chain model it reuses). State y = [phi1..4, dphi1..4],
phase-local time t, theta(t) = theta0 + omega t. With chi = S phi (link angles relative
to the shackle), psi = theta + chi, link vectors e_j = s_j L_j u(psi_j) and their
derivatives ep_j = s_j L_j perp(u(psi_j)), the mass points are fixed combinations
P_i = J1 + sum_j WC_ij e_j, so

* M = S^T H S with H_jk = A_jk s_j s_k L_j L_k cos(psi_j - psi_k) + I_j delta_jk,
  A_jk = sum_i m_i WC_ij WC_ik (the reference's M, without the einsums);
* f = S^T h - tau, h_j = sum_k Ahat_jk sin(psi_k - psi_j) psid_k^2 - g mw_j s_j L_j cos psi_j
  - mw_j D omega^2 s_j L_j sin chi_j + ep_j . F + M_f delta_j4, mw_j = sum_i m_i WC_ij,
  tau = k (phi - rest) + c dphi;
* the equations are solved in link space, H psidd = h - S^-T tau, phidd = S^-1 psidd
  (omega is constant, so psidd = S phidd).

Slide mode: the constraints (2-14), (2-15) in joint angles are scleronomic, because the
shackle's rotation cancels in the relative angles:

* C1 = n . J5 - b = sum_j s_j L_j sin chi_j - b (n . J1 = 0), gradient g1 = s L cos chi
  (in chi), C2 = phi_e - theta = chi_4 - phi5, gradient e4;
* Cdd1 = g1 . chidd - (s L sin chi) . chid^2, Cdd2 = chidd_4, Baumgarte
  Cdd + 2 alpha Cd + alpha^2 C = 0;
* the slip of the patch centre Pc = J5 - b n relative to the turning surface is
  d/dt (e_t . J5) = -(s L sin chi) . chid = w . chid; the friction -mu N tanh(v / eps_v)
  e_t acts on J5 (generalized force Ff w in link space), and N n and M_c enter through
  g1 and e4. KKT (link space, 6 x 6):
  [[H, -(g1 - mu tanh(v/eps) w), -e4], [g1^T, 0, 0], [e4^T, 0, 0]] [psidd, N, M_c]
  = [h - S^-T tau, -w . chid^2 - 2 alpha Cd1 - alpha^2 C1, -2 alpha chid_4 - alpha^2 C2].

Touch-down (gap n . J5 - sqrt(a^2 sin^2 d + b^2 cos^2 d) turns negative, d = phi_e - theta):

* flattening: the configuration on C1 = C2 = 0 nearest to the pre-event one in the
  kinetic-energy metric frozen at q- (``project``). bxopt measures that distance in its
  redundant coordinates q = [J1, J5, phi1, phi2, phi3, phi_e, phi4], i.e.
  m4 |dJ5|^2 + I4 dphi_e^2 + (rods' quadratic form in dphi1..3); the peer minimizes
  exactly that as a function of chi by Newton with the analytic Hessian
  (d^2 J5 / d chi_j^2 = -e_j). ``metric="joint"`` uses dphi^T M_r(q-) dphi instead.
* plastic impact (``impact``): M_r(q+) (dphi+ - dphi-) = G_r^T Lam + corr, G_r dphi+ = 0
  (G_r = [g1; e4] S, dC/dt = 0 in these coordinates). bxopt keeps the Cartesian velocity of
  the body centre J5 through the flattening (its velocities are coordinates of their own),
  which adds corr = m4 dJ5/dphi(q+)^T (V5(q-, dphi-) - V5(q+, dphi-)) to the pre-impact
  momentum; ``momentum="joint"`` drops corr (joint rates carried through the flattening).

Release: N < 0 after ``contact.min_dwell``; if N is negative when the dwell ends the release
is at that time; at most ``contact.max_contacts`` touch-downs, then the body stays in contact.

Plan view (SF2a, ``PlanView``): (beta1, beta4), a1 = theta_y + beta1, a_e = a1 - beta4;
the toe on the circle of radius Rt = R + D cos theta_p about the vertical axis, masses at the
projected mid-segments s_i from the toe, rods m_i Lp_i^2 / 12 turning at w1 = omega + beta1',
the body (I4p = m4 (a^2 + c^2) / 5) at J5 = J1 - L_t u(a1) - L_b u(a_e) turning at
w_e = w1 - beta4'. With kappa = Rt omega^2 - g_incline g sin theta_p (the centrifugal
pull of the turning pallet minus the incline's gravity towards the pivot, both along
u(theta_y)), ms1 = sum_i m_i s_i:

* M11 = sum_i (m_i s_i^2 + I_i) + m4 (L_t^2 + L_b^2 + 2 L_t L_b cos b4) + I4p,
  M12 = -m4 (L_t L_b cos b4 + L_b^2) - I4p, M22 = m4 L_b^2 + I4p;
* f1 = kappa (ms1 sin b1 + m4 (L_t sin b1 + L_b sin(b1 - b4))) + m4 L_t L_b (w1^2 - w_e^2) sin b4
  - k1 (b1 - r1) - c1 b1', f2 = -m4 L_b (kappa sin(b1 - b4) + L_t w1^2 sin b4) - k4 (b4 - r4) - c4 b4'.

Fixed-step RK5 (``run_peer_rk5``): the same phases, transitions and event rules with
``studies.bench.peers.reference.rk5_thesis``'s stage formula (``rk5_step``). Each output interval is cut into
ceil(dt / h) equal steps (h' = 1/3 ms for h = 0.4 ms on the 1 ms grid; no interpolation), the
load's kinks and dwell ends are step ends; the indicators are checked at each step end and a
sign change is located by bisection with RK5 steps from the step's start, to 1e-10 s.

Times: phase-local; a phase's samples are bxopt's output grid (``output_grid``:
T k / n, n = ceil(T / dt)), each event time twice (pre- and post-event state), and the phase
durations follow ``bxopt.hybrid.phases.phase_duration`` (SF2b stops at theta = 90 deg). Global
time = phase-local + the sum of the previous phases' durations.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg.lapack import dgesv, dposv

from bxopt.params import Phase, Scenario
from bxopt.readings import old_readings
from studies.bench.peers.reference import C5, SIGN, ReferenceModel, W
from studies.bench.peers.reference import rk5_step as _ref_rk5_step

ROOT = Path(__file__).resolve().parents[3]
HYBRID_TOML = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"

#: chi = S phi is inverted by phi = S_INV chi (phi1 = chi1, phi2 = chi1 - chi2, ...).
S_INV = np.array([[1.0, 0.0, 0.0, 0.0],
                  [1.0, -1.0, 0.0, 0.0],
                  [0.0, -1.0, 1.0, 0.0],
                  [0.0, 0.0, 1.0, -1.0]])
#: Mass points from the link vectors: P_i = J1 + sum_j WC_ij e_j.
WC = W @ C5
E4 = np.array([0.0, 0.0, 0.0, 1.0])
#: Newton tolerance of the flattening projection (rad, on chi and on C).
PROJECTION_TOL = 1e-14
METHODS = ("LSODA", "DOP853", "Radau")


def phase_duration(phase: Phase, theta0: float) -> float:
    """Simulated duration of a phase, s: an SF2b phase stops at vertical if that comes first."""
    if phase.kind == "SF2b":
        return min(phase.duration, (math.pi / 2 - theta0) / phase.omega)
    return phase.duration


def output_grid(T: float, dt: float) -> np.ndarray:
    """Phase-local output times T k / n, k = 0..n, n = ceil(T / dt) (bxopt's grid), s."""
    n = max(1, int(math.ceil(T / dt - 1e-9)))
    return T * np.linspace(0.0, 1.0, n + 1)


# =========================================================================== side plane
class SidePlane(ReferenceModel):
    """The side-plane chain in joint angles, free or sliding on the shackle (rigid contact).

    ``mode`` ("free" or "slide") selects ``rhs``; ``rhs_free`` and ``rhs_slide`` are the
    two right-hand sides (pass them to the integrator directly). ``nfev`` counts both;
    ``nkkt_events`` counts the extra KKT solves of the release indicator.
    """

    def __init__(self, scenario: Scenario, phase: Phase, theta0: float | None = None) -> None:
        super().__init__(scenario, phase, theta0)
        b, c = scenario.bird, phase.contact
        sl = SIGN * self.L
        self.sl = sl
        self.mw = self.m @ WC                                   # sum_i m_i WC_ij
        self.Ahat = (WC.T @ (self.m[:, None] * WC)) * np.outer(sl, sl)
        self.Ahat_rods = (WC[:3].T @ (self.m[:3, None] * WC[:3])) * np.outer(sl, sl)
        self.diagI = np.diag(self.I)
        self.c_grav = -self.g * self.mw * sl                    # h_j += c_grav_j cos psi_j
        self.c_toe = -self.mw * self.D * self.omega ** 2 * sl   # h_j += c_toe_j sin chi_j
        self.a_ax, self.b_ax = float(b.a), float(b.b)
        self.mu, self.eps_v = float(c.mu), float(c.eps_v)
        self.alpha = float(scenario.solver.baumgarte)
        self.mode = "free"
        self.nkkt_events = 0
        self.Ahat2 = np.hstack([self.Ahat, self.Ahat])
        self.k_, self.c_, self.rest_ = self.k.tolist(), self.c.tolist(), self.rest.tolist()
        self._U = np.empty((2, 8))
        self._K = np.zeros((6, 6))
        self._K[:4, 5] = -E4
        self._K[5, :4] = E4
        self._b6 = np.zeros(6)
        self._last = (math.nan, None, 0.0)                      # (t, y, N) of the last slide solve

    # ------------------------------------------------------------------ kinematics
    def theta(self, t: float) -> float:
        return self.theta0 + self.omega * t

    def _core(self, t: float, y: np.ndarray):
        """chi (4,), chid (4,), sin chi (4,) or None, H (4, 4) and r = h - S^-T tau (4,)."""
        th = self.theta0 + self.omega * t
        w = self.omega
        p0, p1, p2, p3, d0, d1, d2, d3 = y.tolist()
        x1 = p0 - p1
        x2 = x1 + p2
        u1 = d0 - d1
        u2 = u1 + d2
        chi = np.array((p0, x1, x2, x2 - p3))
        chid = np.array((d0, u1, u2, u2 - d3))
        U = self._U                                              # [[cos psi, sin psi], [sin psi, -cos psi]]
        psi = chi + th
        np.cos(psi, out=U[0, :4])
        np.sin(psi, out=U[1, :4])
        U[0, 4:] = U[1, :4]
        np.negative(U[0, :4], out=U[1, 4:])
        AG = self.Ahat2 * (U[:, :4].T @ U)                       # Ahat * [cos(psi_j - psi_k), sin(psi_k - psi_j)]
        H = AG[:, :4] + self.diagI
        psid = chid + w
        k, c, rest = self.k_, self.c_, self.rest_
        t0 = k[0] * (p0 - rest[0]) + c[0] * d0                   # joint torques tau_i
        t1 = k[1] * (p1 - rest[1]) + c[1] * d1
        t2 = k[2] * (p2 - rest[2]) + c[2] * d2
        t3 = k[3] * (p3 - rest[3]) + c[3] * d3
        r = AG[:, 4:] @ (psid * psid) + self.c_grav * U[0, :4] - np.array((t0 + t1, -t1 - t2, t2 + t3, -t3))
        sc = None
        if w != 0.0:
            sc = np.sin(chi)
            r += self.c_toe * sc
        mag = self.finger_magnitude(t)
        if mag != 0.0:
            Fx, Fy = mag * self.f_dir
            r += self.sl * (Fy * U[0, :4] - Fx * U[1, :4])
            dX, dY = self.finger.lever
            r[3] += Fx * dY - Fy * dX
        return chi, chid, sc, H, r

    @staticmethod
    def _phidd(psidd: np.ndarray) -> tuple[float, float, float, float]:
        a0, a1, a2, a3 = psidd.tolist()
        return a0, a0 - a1, a2 - a1, a2 - a3

    # ------------------------------------------------------------------ right-hand sides
    def rhs_free(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt of the free chain (rad/s, rad/s^2)."""
        self.nfev += 1
        _, _, _, H, r = self._core(t, y)
        _, x, info = dposv(H, r)
        if info:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (dposv info {info})")
        return np.array((*y[4:].tolist(), *self._phidd(x)))

    def _kkt(self, t: float, y: np.ndarray) -> np.ndarray:
        """[psidd (4), N, M_c] of the sliding mode."""
        chi, chid, sc, H, r = self._core(t, y)
        if sc is None:
            sc = np.sin(chi)
        K, b6, sl = self._K, self._b6, self.sl
        g1 = sl * np.cos(chi)
        w = -sl * sc
        v = float(w @ chid)
        K[:4, :4] = H
        K[:4, 4] = self.mu * math.tanh(v / self.eps_v) * w - g1
        K[4, :4] = g1
        C1 = float(sl @ sc) - self.b_ax
        C2 = chi[3] - self.phi5
        al = self.alpha
        b6[:4] = r
        b6[4] = -float(w @ (chid * chid)) - 2.0 * al * float(g1 @ chid) - al * al * C1
        b6[5] = -2.0 * al * chid[3] - al * al * C2
        _, _, z, info = dgesv(K, b6)
        if info:
            raise np.linalg.LinAlgError(f"singular sliding-mode KKT matrix (dgesv info {info})")
        return z

    def rhs_slide(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt with the body flattened and sliding on the shackle."""
        self.nfev += 1
        z = self._kkt(t, y)
        self._last = (t, y.copy(), z[4])
        return np.array((*y[4:].tolist(), *self._phidd(z[:4])))

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float)
        return self.rhs_slide(t, y) if self.mode == "slide" else self.rhs_free(t, y)

    # ------------------------------------------------------------------ indicators
    def gap(self, t: float, y: np.ndarray) -> float:
        """Height of the body ellipse's lowest point above the shackle line, m."""
        p0, p1, p2, p3 = y[:4].tolist()
        c0, c1, c2 = p0, p0 - p1, p0 - p1 + p2
        c3 = c2 - p3
        sl = self.sl
        h = sl[0] * math.sin(c0) + sl[1] * math.sin(c1) + sl[2] * math.sin(c2) + sl[3] * math.sin(c3)
        d = c3 - self.phi5
        return h - math.sqrt((self.a_ax * math.sin(d)) ** 2 + (self.b_ax * math.cos(d)) ** 2)

    def normal_force(self, t: float, y: np.ndarray) -> float:
        """Normal force on the body in sliding mode, N (from the last rhs call if at that state)."""
        tl, yl, N = self._last
        if t == tl and np.array_equal(y, yl):
            return float(N)
        self.nkkt_events += 1
        return float(self._kkt(t, np.asarray(y, float))[4])

    def contact_forces(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """(N, M_c) in sliding mode, N and N m."""
        z = self._kkt(t, np.asarray(y, float))
        return float(z[4]), float(z[5])

    def slide_residuals(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C, Cd) of the sliding constraints, m and rad, m/s and rad/s."""
        y = np.asarray(y, float)
        chi, chid = to_chi(y[:4]), to_chi(y[4:])
        C = np.array([float(self.sl @ np.sin(chi)) - self.b_ax, chi[3] - self.phi5])
        Cd = np.array([float((self.sl * np.cos(chi)) @ chid), chid[3]])
        return C, Cd

    # ------------------------------------------------------------------ events
    def _links(self, t: float, chi: np.ndarray):
        """Link vectors e and ep = de/dchi, both (4, 2), at link angles chi."""
        psi = self.theta(t) + chi
        cp, sp = np.cos(psi), np.sin(psi)
        e = np.stack([self.sl * cp, self.sl * sp], axis=1)
        ep = np.stack([-self.sl * sp, self.sl * cp], axis=1)
        return e, ep, cp, sp

    def _H(self, cp: np.ndarray, sp: np.ndarray, rods_only: bool = False) -> np.ndarray:
        A = self.Ahat_rods if rods_only else self.Ahat
        return A * (np.outer(cp, cp) + np.outer(sp, sp)) + self.diagI

    def project(self, t: float, phi: np.ndarray, metric: str = "bxopt") -> np.ndarray:
        """The configuration on C1 = C2 = 0 nearest to ``phi`` in the kinetic-energy metric
        frozen at phi (see the module docstring; metric "bxopt" or "joint"), by Newton."""
        chi_m = to_chi(np.asarray(phi, float))
        e_m, ep_m, cp, sp = self._links(t, chi_m)
        if metric == "bxopt":
            Hq = self._H(cp, sp, rods_only=True)     # rods in chi1..3, I4 on chi4 (phi_e)
            m4 = self.m[3]
        elif metric == "joint":
            Hq = self._H(cp, sp)                     # M_r = S^T H S, so dphi^T M_r dphi = dchi^T H dchi
            m4 = 0.0
        else:
            raise ValueError(f"metric must be 'bxopt' or 'joint', not {metric!r}")
        J5m = e_m.sum(axis=0)
        chi = chi_m.copy()
        lam = np.zeros(2)
        K = np.zeros((6, 6))
        K[:4, 5] = -E4
        K[5, :4] = E4
        for _ in range(50):
            e, ep, _, _ = self._links(t, chi)
            dJ5 = e.sum(axis=0) - J5m
            sn = np.sin(chi)
            g1 = self.sl * np.cos(chi)
            C = np.array([float(self.sl @ sn) - self.b_ax, chi[3] - self.phi5])
            grad = Hq @ (chi - chi_m) + m4 * (ep @ dJ5) - lam[0] * g1 - lam[1] * E4
            hess = Hq + m4 * (ep @ ep.T - np.diag(e @ dJ5)) + lam[0] * np.diag(self.sl * sn)
            K[:4, :4] = hess
            K[:4, 4] = -g1
            K[4, :4] = g1
            d = np.linalg.solve(K, -np.concatenate([grad, C]))
            chi += d[:4]
            lam += d[4:]
            if np.max(np.abs(d[:4])) < PROJECTION_TOL and np.max(np.abs(C)) < PROJECTION_TOL:
                return S_INV @ chi
        raise RuntimeError(f"flattening projection did not converge (|C| = {np.max(np.abs(C)):.2e})")

    def impact(self, t: float, y: np.ndarray, phi_before: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Plastic impact onto the sliding constraints: y = [phi (on them), dphi-].

        Returns (y+ = [phi, dphi+], [normal impulse N s, moment impulse N m s]); the
        positions are kept. With ``phi_before`` (the configuration before the flattening)
        the pre-impact momentum carries the body centre's Cartesian velocity through the
        flattening, as bxopt does; without it the joint rates (see the module docstring)."""
        y = np.asarray(y, float)
        chi = to_chi(y[:4])
        u_m = to_chi(y[4:])
        _, ep, cp, sp = self._links(t, chi)
        H = self._H(cp, sp)
        p_m = H @ u_m
        if phi_before is not None:
            ep_b = self._links(t, to_chi(np.asarray(phi_before, float)))[1]
            dV5 = (ep_b - ep).T @ (u_m + self.omega)          # V5(q-, dphi-) - V5(q+, dphi-)
            p_m = p_m + self.m[3] * (ep @ dV5)
        g1 = self.sl * np.cos(chi)
        K = np.zeros((6, 6))
        K[:4, :4] = H
        K[:4, 4], K[:4, 5] = -g1, -E4
        K[4, :4], K[5, :4] = g1, E4
        z = np.linalg.solve(K, np.concatenate([p_m, [0.0, 0.0]]))
        return np.concatenate([y[:4], S_INV @ z[:4]]), z[4:]


def to_chi(phi: np.ndarray) -> np.ndarray:
    """chi = S phi: link angles relative to the shackle (or their rates)."""
    p0, p1, p2, p3 = phi[0], phi[1], phi[2], phi[3]
    return np.array([p0, p0 - p1, p0 - p1 + p2, p0 - p1 + p2 - p3], float)


# =========================================================================== plan view
class PlanView:
    """SF-2a's plan view in (beta1, beta4), free (no walls). State y = [b1, b4, b1', b4']."""

    def __init__(self, scenario: Scenario, phase: Phase, theta0: float, slope: float,
                 lengths: tuple[float, float]) -> None:
        if phase.contact.model != "none":
            raise NotImplementedError("the peer's plan view has no sidewalls (contact 'none' only)")
        b, j, pal = scenario.bird, scenario.joints, phase.pallet
        m = np.asarray(b.m, float)
        L_t, L_b = lengths
        Ls = b.L[0] + b.L[1] + b.L[2]
        Lp = [L_t * b.L[i] / Ls for i in range(3)]
        s = [Lp[0] / 2, Lp[0] + Lp[1] / 2, Lp[0] + Lp[1] + Lp[2] / 2]   # mass points from the toe
        self.theta0, self.omega = float(theta0), float(phase.omega)
        self.L_t, self.L_b, self.m4 = float(L_t), float(L_b), float(m[3])
        self.I4p = float(m[3] * (b.a ** 2 + b.c ** 2) / 5)
        self.M_rods = float(sum(m[i] * s[i] ** 2 + m[i] * Lp[i] ** 2 / 12 for i in range(3)))
        self.ms1 = float(sum(m[i] * s[i] for i in range(3)))
        Rt = scenario.shackle.R + scenario.shackle.D * math.cos(slope)
        g_in = float(pal.gravity) * scenario.g * math.sin(slope)
        self.kappa = Rt * self.omega ** 2 - g_in
        self.k1, self.k4 = float(j.k[0]), float(j.k[3])
        self.c1, self.c4 = float(j.damping[0]), float(j.damping[3])
        self.r1, self.r4 = float(pal.rest[0]), float(pal.rest[1])
        self.nfev = 0

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        self.nfev += 1
        b1, b4, d1, d4 = y.tolist()
        Lt, Lb, m4, I4, ka = self.L_t, self.L_b, self.m4, self.I4p, self.kappa
        cb4, sb4 = math.cos(b4), math.sin(b4)
        s1, s14 = math.sin(b1), math.sin(b1 - b4)
        w1 = self.omega + d1
        we = w1 - d4
        M11 = self.M_rods + m4 * (Lt * Lt + Lb * Lb + 2 * Lt * Lb * cb4) + I4
        M12 = -m4 * (Lt * Lb * cb4 + Lb * Lb) - I4
        M22 = m4 * Lb * Lb + I4
        f1 = ka * (self.ms1 * s1 + m4 * (Lt * s1 + Lb * s14)) + m4 * Lt * Lb * (w1 * w1 - we * we) * sb4 \
            - self.k1 * (b1 - self.r1) - self.c1 * d1
        f2 = -m4 * Lb * (ka * s14 + Lt * w1 * w1 * sb4) - self.k4 * (b4 - self.r4) - self.c4 * d4
        det = M11 * M22 - M12 * M12
        return np.array((d1, d4, (M22 * f1 - M12 * f2) / det, (M11 * f2 - M12 * f1) / det))


# =========================================================================== driver
#: A phase integrator: solve(fun, t0, y0, t1, grid, stops=(), event=None) -> (times, states,
#: t_event or None, y_event or the state at t1); the times are the grid points in (t0, t1]
#: passed before the event, ``event`` a terminal indicator crossing zero downwards.
Solve = Callable[..., tuple]


def _solve(fun, t0: float, y0: np.ndarray, t1: float, grid: np.ndarray, method: str, rtol: float,
           atol: float, stops=(), event=None):
    """Integrate from t0 to t1, restarting at ``stops`` (kinks of the load), recording the grid
    points in (t0, t1]. Returns (times, states, t_event or None, y_event)."""
    edges = [t0, *sorted(s for s in stops if t0 < s < t1), t1]
    ts, ys = [], []
    y = y0
    if event is not None:
        event.terminal, event.direction = True, -1.0
    for a, b in zip(edges[:-1], edges[1:]):
        te = grid[(grid > a + 1e-12) & (grid <= b)]
        if not te.size or te[-1] != b:
            te_all = np.append(te, b)
        else:
            te_all = te
        r = solve_ivp(fun, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=te_all,
                      events=event)
        if r.status < 0:
            raise RuntimeError(f"solve_ivp ({method}) failed on [{a:g}, {b:g}] s: {r.message}")
        keep = np.isin(r.t, te)
        ts.append(r.t[keep])
        ys.append(r.y.T[keep])
        if r.status == 1:
            return np.concatenate(ts), np.concatenate(ys), float(r.t_events[0][0]), r.y_events[0][0].copy()
        y = r.y[:, -1]
    return np.concatenate(ts), np.concatenate(ys), None, y


def _scipy_solver(method: str, rtol: float, atol: float) -> Solve:
    def solve(fun, t0, y0, t1, grid, stops=(), event=None):
        return _solve(fun, t0, y0, t1, grid, method, rtol, atol, stops, event)
    return solve


def _run_side(scenario: Scenario, phase: Phase, theta0: float, T: float, grid: np.ndarray, solve: Solve,
              t_glob: float, events: list, metric: str, momentum: str):
    model = SidePlane(scenario, phase, theta0)
    contact = phase.contact
    if contact.model not in ("none", "rigid"):
        raise NotImplementedError(f"the peer has contact 'none' or 'rigid', not {contact.model!r}")
    y = np.r_[phase.initial.phi, phase.initial.dphi].astype(float)
    if contact.model == "rigid" and model.gap(0.0, y) < 0:
        raise ValueError(f"phase {phase.name}: the body starts inside the shackle surface")
    stops = model.breakpoints(0.0, T)
    ts, ys = [np.array([0.0])], [y[None, :]]
    t, mode, n_touch, release_after = 0.0, "free", 0, 0.0
    gap_ev = (lambda tt, yy: model.gap(tt, yy)) if contact.model == "rigid" else None
    while t < T:
        if mode == "free":
            tg, yg, t_ev, y_ev = solve(model.rhs_free, t, y, T, grid, stops, gap_ev)
            kind = "touchdown"
        else:
            if n_touch >= contact.max_contacts:
                tg, yg, t_ev, y_ev = solve(model.rhs_slide, t, y, T, grid, stops)
            else:
                t_ev = None
                if release_after > t:             # the dwell: no release check
                    td = min(release_after, T)
                    tg, yg, _, y = solve(model.rhs_slide, t, y, td, grid, stops)
                    ts.append(tg)
                    ys.append(yg)
                    t = td
                    if t >= T:
                        break
                    if model.normal_force(t, y) < 0:
                        t_ev, y_ev, tg, yg = t, y, np.empty(0), np.empty((0, 8))
                if t_ev is None:
                    def n_ev(tt, yy):
                        return model.normal_force(tt, yy)
                    tg, yg, t_ev, y_ev = solve(model.rhs_slide, t, y, T, grid, stops, n_ev)
            kind = "release"
        ts.append(tg)
        ys.append(yg)
        if t_ev is None:
            break
        ev = {"kind": kind, "phase": phase.name, "t": t_glob + t_ev, "t_local": t_ev, "y_before": y_ev.copy()}
        if kind == "touchdown":
            phi_p = model.project(t_ev, y_ev[:4], metric)
            y, lam = model.impact(t_ev, np.r_[phi_p, y_ev[4:]], y_ev[:4] if momentum == "bxopt" else None)
            n_touch += 1
            release_after = t_ev + contact.min_dwell
            ev.update(impulse_normal_Ns=float(lam[0]), impulse_moment_Nms=float(lam[1]),
                      flattening_rotation_rad=float(to_chi(phi_p)[3] - to_chi(y_ev[:4])[3]))
            mode = "slide"
        else:
            y = y_ev
            mode = "free"
        ev["y_after"] = y.copy()
        model.mode = mode
        events.append(ev)
        if kind == "touchdown" and n_touch >= contact.max_contacts:
            events.append({"kind": "zeno_guard", "phase": phase.name, "t": t_glob + t_ev, "t_local": t_ev})
        ts += [np.array([t_ev]), np.array([t_ev])]
        ys += [y_ev[None, :], y[None, :]]
        t = t_ev
    Y = np.concatenate(ys)
    return np.concatenate(ts), Y[:, :4], model.nfev, model.nkkt_events, mode


def _run_plan(scenario, phase, theta0, slope, lengths, T, grid, solve: Solve):
    model = PlanView(scenario, phase, theta0, slope, lengths)
    ini = phase.initial
    y0 = np.array([ini.phi[0], ini.phi[3], ini.dphi[0], ini.dphi[3]], float)
    tg, yg, _, _ = solve(model.rhs, 0.0, y0, T, grid)
    t = np.r_[0.0, tg]
    Y = np.vstack([y0, yg])
    phi = np.zeros((len(t), 4))
    phi[:, 0], phi[:, 3] = Y[:, 0], Y[:, 1]
    return t, phi, model.nfev


def _run_phases(scenario: Scenario, t_eval_dt: float, solve: Solve, metric: str, momentum: str):
    """Every phase of ``scenario`` with the phase integrator ``solve``: (phases, events, nfev, nkkt)."""
    if momentum not in ("bxopt", "joint"):
        raise ValueError(f"momentum must be 'bxopt' or 'joint', not {momentum!r}")
    slope, yaw, t_glob = float(scenario.shackle.theta), 0.0, 0.0
    plan_lengths = None
    out, events = [], []
    nfev = nkkt = 0
    for phase in scenario.phases:
        if phase.initial is None:
            raise NotImplementedError(f"phase {phase.name}: the peer needs each phase's initial state")
        if phase.kind == "SF2a":
            T = phase_duration(phase, yaw)
            pal, cp = phase.pallet, math.cos(slope)
            Ls = sum(scenario.bird.L[:3])
            lengths = (pal.L_t if pal.L_t is not None else
                       (plan_lengths[0] if plan_lengths else Ls * cp),
                       pal.L_b if pal.L_b is not None else
                       (plan_lengths[1] if plan_lengths else scenario.bird.L[3] * cp))
            grid = output_grid(T, t_eval_dt)
            t, phi, nf = _run_plan(scenario, phase, yaw, slope, lengths, T, grid, solve)
            nfev += nf
            yaw += phase.omega * T
        else:
            T = phase_duration(phase, slope)
            grid = output_grid(T, t_eval_dt)
            t, phi, nf, nk, _ = _run_side(scenario, phase, slope, T, grid, solve, t_glob, events, metric, momentum)
            nfev += nf
            nkkt += nk
            ref = ReferenceModel(scenario, phase, slope)
            pos = ref.positions(T, np.r_[phi[-1], np.zeros(4)])
            plan_lengths = (float(pos["J1"][0] - pos["J4"][0]), float(pos["J4"][0] - pos["J5"][0]))
            slope += phase.omega * T
        out.append({"name": phase.name, "kind": phase.kind, "t_start": t_glob, "duration": T, "t": t,
                    "phi": phi})
        t_glob += T
    return out, events, nfev, nkkt


def run_peer(scenario: Scenario, method: str = "DOP853", rtol: float = 1e-8, atol: float = 1e-10,
             t_eval_dt: float = 1e-3, *, metric: str = "bxopt", momentum: str = "bxopt") -> dict:
    """Run every phase of ``scenario`` (each from its ``initial`` state) with scipy's
    ``solve_ivp`` (``method``, ``rtol``, ``atol``) on the numpy peer.

    Returns {"phases": [{"name", "kind", "t_start" (global, s), "duration" (s), "t" (phase-local,
    s: the output grid plus each event time twice, pre and post), "phi" ((n, 4) rad; SF2a:
    beta1, 0, 0, beta4)}], "events": [{"kind", "phase", "t" (global), "t_local", ...}],
    "nfev" (right-hand-side calls, the implicit methods' finite-difference Jacobians
    included), "nkkt_events" (extra KKT solves of the release indicator), "wall_s"}.
    ``metric`` and ``momentum`` choose the touch-down map ("bxopt" or "joint", see the
    module docstring)."""
    w0 = time.perf_counter()
    out, events, nfev, nkkt = _run_phases(scenario, t_eval_dt, _scipy_solver(method, rtol, atol), metric,
                                          momentum)
    return {"phases": out, "events": events, "nfev": nfev, "nkkt_events": nkkt, "method": method,
            "rtol": rtol, "atol": atol, "dt": t_eval_dt, "wall_s": time.perf_counter() - w0}


# =========================================================================== fixed-step RK5
#: Event location: the bisection stops when the bracket is this short, s.
RK5_EVENT_XTOL = 1e-10
#: Step ends closer than this to a previous one (or to the start) are merged, s.
RK5_TIME_TOL = 1e-12


def rk5_step(f, t: float, y: np.ndarray, hh: float, a1: np.ndarray | None = None) -> np.ndarray:
    """One step of length hh of ``studies.bench.peers.reference.rk5_thesis`` (Butcher's fifth-order
    Runge-Kutta, thesis eq 3-21): ``studies.bench.peers.reference.rk5_step``, the step rk5_thesis takes
    (``test_rk5_step_is_rk5_thesis``). ``a1`` = f(t, y) when already known."""
    return _ref_rk5_step(f, t, y, hh, a1)


def rk5_lattice(grid: np.ndarray, h: float) -> tuple[np.ndarray, float]:
    """The RK5 step ends of a phase: each output interval of ``grid`` cut into
    m = ceil(dt / h) equal steps, so every output time is a step end. Returns (step ends incl.
    grid[0], the step h' = dt / m actually taken, s); h' <= h (1/3 ms for h = 0.4 ms and the
    1 ms grid, 0.2 ms for h = 0.2 ms)."""
    d = np.diff(grid)
    dt = float(d.max())
    m = max(1, int(math.ceil(dt / h - 1e-9)))
    lat = (grid[:-1, None] + d[:, None] * (np.arange(m) / m)).ravel()
    return np.append(lat, grid[-1]), dt / m


def _solve_rk5(fun, t0: float, y0: np.ndarray, t1: float, grid: np.ndarray, h: float, stops=(), event=None):
    """``_solve``'s contract with fixed RK5 steps: the step ends are ``rk5_lattice`` points in
    (t0, t1), the load's kinks ``stops`` and t1 (so the first step after an event, which starts
    at the event time, is shorter and lands back on the lattice). ``event`` (terminal, downward,
    scipy's rule g- >= 0 >= g+) is checked at each step end; on a sign change its time is
    located by bisection with RK5 steps of the trial length from that step's start, to a
    bracket of ``RK5_EVENT_XTOL``; the event is the bracket's late end (indicator <= 0)."""
    tol = RK5_TIME_TOL
    lat = rk5_lattice(grid, h)[0]
    ends = lat[(lat > t0 + tol) & (lat < t1 - tol)]
    kinks = [s for s in stops if t0 + tol < s < t1 - tol and np.min(np.abs(ends - s), initial=np.inf) > tol]
    ends = np.sort(np.r_[ends, kinks, t1])
    record = np.isin(ends, grid[grid > t0 + tol])
    ts, ys = [], []
    t, y = float(t0), np.asarray(y0, float)
    a1 = fun(t, y) if ends.size else None
    g = event(t, y) if event is not None else 0.0
    for i, e in enumerate(ends.tolist()):
        hh = e - t
        y_new = rk5_step(fun, t, y, hh, a1)
        last = i == ends.size - 1
        a1_new = None if last else fun(e, y_new)     # first: the release indicator reuses this KKT solve
        if event is not None:
            g_new = event(e, y_new)
            if g >= 0.0 >= g_new:
                lo, hi, y_hi = 0.0, hh, y_new
                while hi - lo > RK5_EVENT_XTOL:
                    mid = 0.5 * (lo + hi)
                    y_mid = rk5_step(fun, t, y, mid, a1)
                    if event(t + mid, y_mid) <= 0.0:
                        hi, y_hi = mid, y_mid
                    else:
                        lo = mid
                t_ev = e if hi == hh else t + hi
                return (np.array(ts, float), np.array(ys, float).reshape(-1, y.size), t_ev, y_hi.copy())
            g = g_new
        t, y, a1 = e, y_new, a1_new
        if record[i]:
            ts.append(t)
            ys.append(y)
    return np.array(ts, float), np.array(ys, float).reshape(-1, y.size), None, y


def _rk5_solver(h: float) -> Solve:
    def solve(fun, t0, y0, t1, grid, stops=(), event=None):
        return _solve_rk5(fun, t0, y0, t1, grid, h, stops, event)
    return solve


def run_peer_rk5(scenario: Scenario, h: float = 4e-4, t_eval_dt: float = 1e-3, *, metric: str = "bxopt",
                 momentum: str = "bxopt") -> dict:
    """``run_peer`` (the same models, mode switches, touch-down map, dwell, contact limit and
    restarts at the load's kinks) integrated by the thesis's fixed-step RK5 (``rk5_step``).

    The steps: each output interval is cut into ceil(t_eval_dt / h) equal steps, h' <= h (the
    samples are step ends, no interpolation; ``rk5_lattice``); the load's kinks and the dwell
    ends are step ends too. Events are checked at each step end and located by bisection to
    1e-10 s (``_solve_rk5``); integration resumes at the event time, its first step shortened
    to the next lattice point. Returns ``run_peer``'s dict ("nfev": every right-hand-side call,
    the event bisection's included; "nkkt_events": the release indicator's extra KKT solves),
    with "method" "RK5", "h" (requested) and "h_steps" (h' per phase), s."""
    if not h > 0:
        raise ValueError(f"h must be > 0, got {h!r}")
    w0 = time.perf_counter()
    out, events, nfev, nkkt = _run_phases(scenario, t_eval_dt, _rk5_solver(h), metric, momentum)
    h_steps = [rk5_lattice(output_grid(ph["duration"], t_eval_dt), h)[1] for ph in out]
    return {"phases": out, "events": events, "nfev": nfev, "nkkt_events": nkkt, "method": "RK5", "h": h,
            "h_steps": h_steps, "dt": t_eval_dt, "wall_s": time.perf_counter() - w0}


# =========================================================================== check
def bxopt_reference(scenario: Scenario, reltol: float = 1e-10, abstol: float = 1e-12):
    """bxopt's Trajectory of ``scenario`` at the given IDAS tolerances."""
    from bxopt.simulate import simulate

    return simulate(replace(scenario, solver=replace(scenario.solver, reltol=reltol, abstol=abstol)))


def compare(peer: dict, tr) -> dict:
    """Differences between a peer run and a bxopt Trajectory ``tr``.

    Events (touchdown, release) are paired in order; "dt_events" lists |t_peer - t_bxopt|.
    Angles: where a phase has the same sample structure in both (same count, the times
    within 1e-6 s), sample by sample, the pre- and post-event samples included; otherwise on
    the output-grid samples only. Returns {"dt_events", "event_kinds_match", "dphi_max"
    (rad, all phases), "per_phase": {name: {"dphi_max", "n", "paired_by"}}}."""
    bx_ev = [e for e in tr.events if e["kind"] in ("touchdown", "release")]
    pe_ev = [e for e in peer["events"] if e["kind"] in ("touchdown", "release")]
    kinds_match = [e["kind"] for e in bx_ev] == [e["kind"] for e in pe_ev]
    dt_ev = [abs(a["t"] - float(b["t"])) for a, b in zip(pe_ev, bx_ev)]
    per = {}
    bx_phi = np.column_stack([tr[f"phi{i}"] for i in range(1, 5)])
    for ph in peer["phases"]:
        sel = np.nonzero(tr.phase == ph["name"])[0]
        tb = tr.t[sel] - ph["t_start"]
        pb = bx_phi[sel]
        tp, pp = ph["t"], ph["phi"]
        if len(tb) == len(tp) and np.max(np.abs(tb - tp)) < 1e-6:
            d = np.abs(pp - pb)
            how = "sample"
        else:
            ev_t = [e["t_local"] for e in peer["events"] if e["phase"] == ph["name"]]
            ev_t += [float(e["t"]) - ph["t_start"] for e in bx_ev if e["phase"] == ph["name"]]
            grid = output_grid(ph["duration"], peer["dt"])

            def on_grid(t, ev_t=ev_t, grid=grid):
                near = np.min(np.abs(grid[None, :] - t[:, None]), axis=1) < 1e-9
                if ev_t:
                    near &= np.min(np.abs(np.asarray(ev_t)[None, :] - t[:, None]), axis=1) > 1e-9
                return near

            ip, ib = np.nonzero(on_grid(tp))[0], np.nonzero(on_grid(tb))[0]
            key = {round(float(tb[i]), 9): i for i in ib}
            pairs = [(i, key[round(float(tp[i]), 9)]) for i in ip if round(float(tp[i]), 9) in key]
            d = np.abs(np.array([pp[i] - pb[j] for i, j in pairs]))
            how = "grid"
        per[ph["name"]] = {"dphi_max": float(d.max()), "n": int(d.shape[0]), "paired_by": how}
    return {"dt_events": dt_ev, "dt_event_max": max(dt_ev, default=0.0), "event_kinds_match": kinds_match,
            "n_events": (len(pe_ev), len(bx_ev)),
            "dphi_max": max(v["dphi_max"] for v in per.values()), "per_phase": per}


def check(scenario: Scenario | None = None, method: str = "DOP853", rtol: float = 1e-10, atol: float = 1e-12,
          bx_reltol: float = 1e-10, bx_abstol: float = 1e-12, tr=None, **kw) -> dict:
    """Run the peer and bxopt (``bxopt.simulate`` at bx_reltol / bx_abstol unless ``tr`` is
    given) on ``scenario`` (default Table 4-2's three functions) and ``compare`` them."""
    from bxopt.config import load_scenario

    sc = old_readings(load_scenario(HYBRID_TOML)) if scenario is None else scenario   # its rules: the 1 ms dwell
    if tr is None:
        tr = bxopt_reference(sc, bx_reltol, bx_abstol)
    peer = run_peer(sc, method, rtol, atol, sc.solver.output_dt, **kw)
    res = compare(peer, tr)
    res["peer"] = peer
    return res


def _main(argv=None) -> None:
    from bxopt.config import load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(HYBRID_TOML))
    ap.add_argument("--rounds", type=int, default=3, help="timed runs per method (median)")
    ap.add_argument("--rtol", type=float, default=1e-8)
    a = ap.parse_args(argv)
    sc = load_scenario(a.scenario)
    tr = bxopt_reference(sc)
    print("peer vs bxopt (IDAS reltol 1e-10, abstol 1e-12):")
    for m, rt in (("DOP853", 1e-10), ("DOP853", 1e-12), ("LSODA", 1e-10), ("Radau", 1e-10)):
        r = check(sc, m, rt, rt * 1e-2, tr=tr)
        print(f"  {m:7s} rtol {rt:.0e}: max |dphi| {r['dphi_max']:.2e} rad, max |dt_event| "
              f"{r['dt_event_max']:.2e} s, events {r['n_events']}, kinds match {r['event_kinds_match']}")
    for var in ({"metric": "joint"}, {"momentum": "joint"}):
        r = check(sc, "DOP853", 1e-10, 1e-12, tr=tr, **var)
        print(f"  touch-down variant {var}: max |dphi| {r['dphi_max']:.2e} rad, max |dt_event| "
              f"{r['dt_event_max']:.2e} s")
    print(f"timing at rtol {a.rtol:g}, atol {a.rtol * 1e-2:g} (median of {a.rounds}):")
    ref = run_peer(sc, "DOP853", 1e-12, 1e-14, sc.solver.output_dt)
    for m in METHODS:
        walls = []
        for _ in range(a.rounds):
            r = run_peer(sc, m, a.rtol, a.rtol * 1e-2, sc.solver.output_dt)
            walls.append(r["wall_s"])
        err = max(float(np.max(np.abs(p["phi"] - q["phi"]))) if p["phi"].shape == q["phi"].shape else math.nan
                  for p, q in zip(r["phases"], ref["phases"]))
        print(f"  {m:7s}: {np.median(walls) * 1e3:8.1f} ms, {r['nfev']:6d} rhs calls, "
              f"{r['nkkt_events']:4d} event KKT solves, max |dphi| vs DOP853 1e-12: {err:.1e} rad")
    walls = []
    for _ in range(a.rounds):
        r = run_peer_rk5(sc, 4e-4, sc.solver.output_dt)
        walls.append(r["wall_s"])
    err = max(float(np.max(np.abs(p["phi"] - q["phi"]))) if p["phi"].shape == q["phi"].shape else math.nan
              for p, q in zip(r["phases"], ref["phases"]))
    print(f"  RK5 0.4 ms: {np.median(walls) * 1e3:5.1f} ms, {r['nfev']:6d} rhs calls, "
          f"{r['nkkt_events']:4d} event KKT solves, max |dphi| vs DOP853 1e-12: {err:.1e} rad")


if __name__ == "__main__":
    _main()
