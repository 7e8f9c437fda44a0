"""The joint-angle ODE: a fast formulation of the free chain (F-1, SF-2b without contact).

In the free mode the five constraints of ``bxopt.dynamics`` (toe pinned, hip cut,
orientation 2-16b) can be solved explicitly: with the joint angles phi = phi1..phi4 as
the only coordinates, every other coordinate of the DAE's q is a function of phi and t,

    J1 = D u(theta(t)),  J5 = J5(J1, phi, theta) (forward kinematics, ``bxopt.kinematics``),
    phi_e = psi4(theta, phi) - phi5,

so q = q(phi, s), v = J dphi + (dq/ds) / T with J = dq/dphi, and the acceleration is
a = J phidd + c(phi, dphi, s). The equations of motion in phi are the DAE model's own
(``bxopt.dynamics.build_model(spec)``: the same energies, joint law, finger profile and
shackle law) projected on the tangent space of the constraint manifold,

    J^T M J phidd = J^T (rhs - M c),

with M and rhs = Q - dV/dq - dDr/dv + dT/dq - (d/dq dT/dv) v - d/dt dT/dv taken from the
DAE's Functions evaluated on SX symbols (``Model.mech`` and ``Model.dae`` at z = 0), so
nothing is re-derived or re-typed. Because G J = 0 the multipliers drop out: these are
Lagrange's equations in the minimal coordinates phi (the reduced Lagrangian
T(q(phi, t), v(phi, dphi, t)) gives the same equations). M_r = J^T M J is symmetric
positive definite (4x4); phidd comes from a symbolic LDL^T solve in SX (no pivoting
needed; cheaper and more accurate than the general symbolic QR of ``ca.solve``). The
constraints hold exactly by construction (no Baumgarte drift, no algebraic unknowns).
Time is the DAE's normalized s (t = t_off + T s) and p is the DAE's parameter vector
(same names and order, so ``simulate.pack_params`` serves both).

Work: the integrated state is x = [phi, dphi, W_diss, W_in] (10): the dissipated and the
input work come from the DAE's own channel definitions (``Model.out``'s P_diss, P_in) at
the full state with z = [a, lam]; lam comes from the dependent-coordinate rows of
G^T lam = M a - rhs (the DAE's KKT system, exact on the manifold), so the energy balance
``E_res`` keeps its meaning. W is in the state rather than a CVODES quadrature: one fused
right-hand side (common subexpressions shared, ``ca.cse``) costs less than CVODES's
separate quadrature pass (measured: 0.61 ms against 0.93 ms on the 0.3 s F-1 case at
matched error), and W is then error-controlled too.

Output channels: ``to_full`` maps [phi, dphi] to the DAE's state [q, v];
``simulate.channels`` of the DAE model computes every channel from it, forces from the
exact KKT solve.

Integrator (stated, by measurement; ``studies/bench`` prints the numbers): CVODES,
Adams-Moulton with functional (fixed-point) iteration. The chain is not stiff at the
tolerances that meet 1e-6 rad: BDF needs ~1.5x the steps of Adams for the same error (its
order is at most 5) and both Newton variants add Jacobian evaluations and linear solves
that fixed-point iteration does without. Measured at matched error (<= 1e-6 rad by the
bench's pick rule, jit, fastest of 60 runs): the 0.3 s F-1 case
Adams-functional 0.59 ms (243 steps), Adams-Newton 0.90 ms, BDF-Newton 1.31 ms; SF-2b
0.19, 0.21, 0.28 ms. The time is mostly CVODES's own per-step work (1.5-2 us a step,
measured on a trivial 8-state ODE), not the right-hand side (~0.3 us compiled), which is
why CasADi's "erk" (a Runge-Kutta 5(4) whose whole stepping loop is generated code under
jit) is faster still on this non-stiff problem (0.38 ms, 0.09 ms; ``METHODS["erk-rk45"]``,
for comparison). A stiff variant (very stiff joints) defeats fixed-point iteration: on
any failure ``integrate`` retries once with BDF-Newton.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from . import kinematics as kin
from .dynamics import ModelSpec, build_model, param_names
from .errors import sundials_reason
from .lagrange import Sym, in_jit_directory
from .laws import shackle_angle
from .reduced import ldl
from .reduced import ldl_solve as ldl_vec

__all__ = ["DEFAULT_METHOD", "FALLBACK_METHOD", "METHODS", "JointODE", "build_joint_ode", "integrate",
           "solver_stats", "supports"]

#: Integrator variants: name -> (CasADi plugin, its options). The CVODES ones are the
#: formulation's; "erk-rk45" (CasADi 3.8's explicit Runge-Kutta 5(4) with dense output,
#: adaptive, whose stepping loop is generated code under jit) is there for comparison.
METHODS = {
    "adams-functional": ("cvodes", {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}),
    "adams-newton": ("cvodes", {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "newton"}),
    "bdf-newton": ("cvodes", {"linear_multistep_method": "bdf", "nonlinear_solver_iteration": "newton"}),
    "erk-rk45": ("erk", {"method": "rk45"}),
}
#: The default variant (fastest at matched accuracy, see the module docstring) and the
#: one retried after a failure (robust for stiff variants).
DEFAULT_METHOD = "adams-functional"
FALLBACK_METHOD = "bdf-newton"
#: Dependent coordinates of q in the free mode (J1x, J1y, J5x, J5y, phi_e): G's columns
#: there form a regular (constant) block, which gives the multipliers.
DEP_IDX = (0, 1, 2, 3, kin.PHIE_IDX)
NX = 8        # [phi, dphi]
NW = 2        # [W_diss, W_in]
#: The default spec of ``build_joint_ode`` (linear joints, half-sine finger, free mode).
FREE_XY = ModelSpec()


def supports(spec: ModelSpec) -> bool:
    """True for the specs the joint-angle ODE covers: the free side-plane chain."""
    return spec.plane == "XY" and spec.mode == "free"


@dataclass(frozen=True, eq=False)
class JointODE:
    """A built joint-angle ODE: CasADi Functions only (pickles, ships to workers).

    ode: (x, p, s) -> dx/ds, x = [phi1..phi4, dphi1..dphi4] (rad, rad/s), normalized time.
    power: (x, p, s) -> [P_diss, P_in] (W), the DAE's channel definitions.
    rhs: (xw, p, s) -> dxw/ds for xw = [x, W_diss, W_in], ode and T * power fused (what
        the integrator runs).
    to_full: (x, p, s) -> the DAE model's state [q, v] (18), on its constraint manifold.
    z_full: (x, p, s) -> the DAE model's z = [qdd, lam] (for checks).
    names: the parameter names (those of ``param_names(spec)``, in order).
    """

    spec: ModelSpec
    names: tuple[str, ...]
    ode: ca.Function
    power: ca.Function
    rhs: ca.Function
    to_full: ca.Function
    z_full: ca.Function

    @staticmethod
    def from_full(x_full: np.ndarray) -> np.ndarray:
        """[phi, dphi] of a DAE state [q, v] (the joint angles are coordinates of q)."""
        x_full = np.asarray(x_full, dtype=float).ravel()
        nq = x_full.size // 2
        idx = list(kin.PHI_IDX)
        return np.concatenate([x_full[idx], x_full[nq:][idx]])

    def integrator(self, grid, reltol: float, abstol: float, max_steps: int = 20000, jit: bool = False,
                   method: str = DEFAULT_METHOD) -> ca.Function:
        """An integrator of xw = [phi, dphi, W_diss, W_in] over the normalized ``grid``
        (CVODES by default; cached per grid, tolerances, step limit, jit and method). jit:
        compile its functions with the system C compiler (-O3; ~1 s per distinct
        integrator, paid at construction)."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
        return _integrator(self, tuple(float(g) for g in grid), float(reltol), float(abstol), int(max_steps),
                           bool(jit), method)


def _ldl_solve(A, b):
    """x = A^-1 b for a small symmetric positive definite SX matrix A, by LDL^T."""
    L, D = ldl(A)
    return ldl_vec(L, D, b)


@lru_cache(maxsize=32)
def build_joint_ode(spec: ModelSpec = FREE_XY) -> JointODE:
    """The joint-angle ODE of a free-mode side-plane spec (cached per spec)."""
    if not supports(spec):
        raise ValueError(f"the joint-angle ODE covers the free side-plane chain only (mode 'free', plane "
                         f"'XY'), got mode {spec.mode!r}, plane {spec.plane!r}")
    model = build_model(spec)
    names = param_names(spec)
    if tuple(model.names) != tuple(names):
        raise AssertionError("the DAE model's parameter vector differs from param_names(spec)")
    P = Sym(names)
    phi = ca.SX.sym("phi", 4)
    dphi = ca.SX.sym("dphi", 4)
    s = ca.SX.sym("s")
    # ---- positions as explicit functions of phi and t (Table 2-1, bxopt.kinematics)
    t = P.t_off + P.T * s
    th = shackle_angle(spec.shackle_law, spec.n_motion, t, P)
    ang = [phi[i] for i in range(4)]
    J1 = kin.toe_position(P.D, th)
    q = ca.SX.zeros(model.nq)
    q[0:2] = J1
    q[2:4] = kin.joints(J1, th, ang, [P.L1, P.L2, P.L3, P.L4])[4]
    for j, i in enumerate(kin.PHI_IDX):
        q[i] = phi[j]
    q[kin.PHIE_IDX] = kin.body_orientation(th, ang, P.phi5)
    J = ca.jacobian(q, phi)
    v = ca.mtimes(J, dphi) + ca.jacobian(q, s) / P.T
    xf = ca.vertcat(q, v)
    c = ca.jtimes(v, phi, dphi) + ca.jacobian(v, s) / P.T           # a = J phidd + c
    # ---- the DAE's M and rhs at the full state; projection on the tangent space
    M, G = model.mech(xf, P.vec, s)[0:2]
    rhs = -model.dae(s, xf, ca.SX.zeros(model.nz), P.vec, ca.SX(0, 1))[1][0:model.nq]   # alg at z = 0
    Mr = ca.mtimes([J.T, M, J])
    br = ca.mtimes(J.T, rhs - ca.mtimes(M, c))
    phidd = _ldl_solve(Mr, br)
    x = ca.vertcat(phi, dphi)
    xdot = P.T * ca.vertcat(dphi, phidd)
    # ---- multipliers (dependent-coordinate rows of G^T lam = M a - rhs) and power channels
    a = ca.mtimes(J, phidd) + c
    r = ca.mtimes(M, a) - rhs
    Gd = G[:, list(DEP_IDX)]
    rd = r[list(DEP_IDX)]
    if not Gd.is_constant():
        raise AssertionError("the free chain's dependent-coordinate block of G should be constant")
    lam = ca.mtimes(ca.DM(np.linalg.inv(np.asarray(ca.DM(Gd)).T)), rd)
    z = ca.vertcat(a, lam)
    y = model.out(xf, z, P.vec, s, ca.SX.zeros(2))
    ch = model.channel_names
    pw = ca.vertcat(y[ch.index("P_diss")], y[ch.index("P_in")])
    xw = ca.SX.sym("xw", NX + NW)
    fused = ca.cse(ca.substitute(ca.vertcat(xdot, P.T * pw), x, xw[0:NX]))
    return JointODE(
        spec=spec, names=tuple(names),
        ode=ca.Function("joint_ode", [x, P.vec, s], [ca.cse(xdot)], ["x", "p", "s"], ["xdot"]),
        power=ca.Function("joint_power", [x, P.vec, s], [ca.cse(pw)], ["x", "p", "s"], ["P"]),
        rhs=ca.Function("joint_rhs", [xw, P.vec, s], [fused], ["xw", "p", "s"], ["xwdot"]),
        to_full=ca.Function("to_full", [x, P.vec, s], [ca.cse(xf)], ["x", "p", "s"], ["x_full"]),
        z_full=ca.Function("z_full", [x, P.vec, s], [ca.cse(z)], ["x", "p", "s"], ["z"]))


@lru_cache(maxsize=256)
def _integrator(jo: JointODE, grid, reltol, abstol, max_steps, jit, method):
    xw = ca.SX.sym("xw", NX + NW)
    p = ca.SX.sym("p", len(jo.names))
    s = ca.SX.sym("s")
    plugin, mopts = METHODS[method]
    opts = dict(reltol=reltol, abstol=abstol, max_num_steps=max_steps, **mopts)
    if plugin == "cvodes":
        opts["disable_internal_warnings"] = True
    dae = dict(x=xw, p=p, t=s, ode=jo.rhs(xw, p, s))
    if jit:
        opts.update(jit=True, compiler="shell", jit_options=dict(flags=["-O3"], verbose=False), jit_cleanup=True)
        with in_jit_directory():
            return ca.integrator("joint_ode", plugin, dae, grid[0], list(grid[1:]), opts)
    return ca.integrator("joint_ode", plugin, dae, grid[0], list(grid[1:]), opts)


def solver_stats(F: ca.Function) -> dict:
    """Steps, right-hand-side evaluations and (CVODES) linear set-ups and error-test
    failures of the last call of an integrator from ``JointODE.integrator``."""
    st = F.stats()
    if "n_steps" in st:            # erk
        return {"nsteps": int(st.get("n_steps", 0)), "nfevals": int(st.get("n_rhs", 0)), "nlinsetups": 0,
                "netfails": int(st.get("n_reject", 0))}
    return {"nsteps": int(st.get("nsteps", 0)), "nfevals": int(st.get("nfevals", 0)),
            "nlinsetups": int(st.get("nlinsetups", 0)), "netfails": int(st.get("netfails", 0))}


def _reason(msg: str) -> str:
    text, known = sundials_reason(msg, "CVODES", "unknown failure")
    return ("joint-ode (CVODES): " if known else "joint-ode: ") + text


def integrate(model, p: np.ndarray, x0: np.ndarray, grid: np.ndarray, reltol: float, abstol: float,
              max_steps: int = 20000, jit: bool = False, method: str = DEFAULT_METHOD) -> dict:
    """``simulate.integrate``'s contract, by the joint-angle ODE of ``model``'s spec.

    x0 is a DAE state [q, v] (consistent, as every phase start is); the run uses its
    joint angles and rates. Returns the DAE states ``x`` (n, 18) and ``W`` (n, 2) at the
    grid points, ``x_reduced`` (n, 8) and the solver statistics. If the method fails,
    BDF-Newton is tried once; if that fails too, RuntimeError with a one-line reason."""
    jo = build_joint_ode(model.spec)
    grid = np.asarray(grid, dtype=float)
    xw0 = np.concatenate([jo.from_full(x0), np.zeros(NW)])
    p = np.asarray(p, dtype=float)
    t0 = time.perf_counter()
    used = method
    try:
        F = jo.integrator(grid, reltol, abstol, max_steps, jit, method)
        r = F(x0=xw0, p=p)
    except RuntimeError as e:
        if method == FALLBACK_METHOD:
            raise RuntimeError(_reason(str(e))) from None
        used = FALLBACK_METHOD
        try:
            F = jo.integrator(grid, reltol, abstol, max_steps, jit, FALLBACK_METHOD)
            r = F(x0=xw0, p=p)
        except RuntimeError as e2:
            raise RuntimeError(_reason(str(e2))) from None
    wall = time.perf_counter() - t0
    XW = np.hstack([xw0[:, None], np.asarray(r["xf"])])
    n = XW.shape[1]
    Xr = XW[:NX]
    X = np.asarray(jo.to_full.map(n)(Xr, np.tile(p[:, None], (1, n)), grid[None, :n]))
    stats = {"wall_s": wall, **solver_stats(F), "formulation": "joint-ode", "method": used}
    return {"x": X.T, "W": XW[NX:].T, "x_reduced": Xr.T, "stats": stats}
