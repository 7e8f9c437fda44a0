"""Every mode of every plane as an ODE in the joint angles: the compiled engine's equations,
and (free side-plane chain) the ``joint-ode`` formulation on CVODES.

The DAE of ``bxopt.model.side`` / ``bxopt.model.plan_view`` carries the whole coordinate vector q and
eliminates nothing. Its first five constraints (toe pinned, hip cut, orientation 2-16b)
are always present and can be solved explicitly: with the joint angles phi as the only
coordinates (phi1..phi4 in the side plane; beta1, beta4 in the plan view), q = q(phi, s)
and v = J dphi + (dq/ds) / T, J = dq/dphi, a = J phidd + c. A mode's remaining (contact)
constraints C_c(q, s), k of them (0, 1 or 2), keep their multipliers lam_c and their
Baumgarte-stabilized acceleration equations. Projecting the DAE's own equations of motion
(``Model.dae`` at z = [a, 0, lam_c]) on the tangent space of the base constraints,

    J^T M J phidd + B lam_c = J^T (rhs0 - M c)         (B = -J^T (G_c^T + dQ/dlam_c))
    G_c J phidd = -(G_c c + Cd_c' terms + 2 alpha Cd_c + alpha^2 C_c),

since G_base J = 0 removes the base multipliers (friction makes B differ from -(G_c J)^T,
so the system is not symmetric). It is solved by a Schur complement: an LDL^T of the
symmetric positive definite M_r = J^T M J (2x2 or 4x4), then the k x k system for lam_c
in closed form. The base multipliers (the shackle's force on the toe among them) follow
from the base-coordinate rows of the DAE's momentum equations at the solved a, lam_c
(a 5x5 solve, constant in the side plane). The full (x, z) then feeds the DAE model's own
channel, power and indicator Functions, so no equation is written twice.

State xr = [phi, dphi, W_diss, W_in] (the works are integrated with the state, so the
energy balance keeps its meaning; normalized time s, t = t_off + T s, p the DAE's
parameter vector).

The ``joint-ode`` formulation (``JointODE``, ``integrate``) is this ODE of the free
side-plane mode, xw = [phi1..phi4, dphi1..dphi4, W_diss, W_in], integrated by CVODES.
W is in the state rather than a CVODES quadrature: one fused right-hand side (common
subexpressions shared, ``ca.cse``) costs less than CVODES's separate quadrature pass
(measured: 0.61 ms against 0.93 ms on the 0.3 s F-1 case at matched error), and W is
then error-controlled too.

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

from ..errors import sundials_reason
from . import kinematics as kin
from .lagrange import Model, Sym, in_jit_directory
from .laws import shackle_angle
from .plan_view import IDX_B1, IDX_B4, plan_q_of_angles
from .side import ModelSpec, build_model, q_of_angles

#: Number of base constraints (toe 2, hip cut 2, orientation 1) in both planes.
N_BASE = 5


def ldl(A):
    """LDL^T factors (L unit lower as nested lists, D list) of a small SPD SX matrix."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for i in range(n):
        for j in range(i):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] * D[k] for k in range(j))) / D[j]
        D[i] = A[i, i] - sum(L[i][k] ** 2 * D[k] for k in range(i))
    return L, D


def ldl_solve(L, D, b):
    n = len(D)
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum(L[i][k] * y[k] for k in range(i))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / D[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))
    return ca.vertcat(*x)


def _small_solve(S, r):
    """S^-1 r for k = 1 or 2 in closed form (k x k SX)."""
    k = S.shape[0]
    if k == 1:
        return r / S[0, 0]
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    return ca.vertcat(S[1, 1] * r[0] - S[0, 1] * r[1], -S[1, 0] * r[0] + S[0, 0] * r[1]) / det


def coordinates(spec: ModelSpec) -> tuple[int, ...]:
    """Positions in q of the reduced coordinates: phi1..phi4 (XY) or beta1, beta4 (XZ)."""
    if spec.plane == "XZ":
        return (IDX_B1, IDX_B4)
    return tuple(kin.PHI_IDX)


def _q_of(spec: ModelSpec, P: Sym, phi, s):
    """q(phi, s) solving the base constraints explicitly (the models' own maps)."""
    th = shackle_angle(spec.shackle_law, spec.n_motion, P.t_off + P.T * s, P)
    if spec.plane == "XZ":
        return plan_q_of_angles(P, th, phi[0], phi[1])
    return q_of_angles(P, th, phi)


@dataclass(frozen=True, eq=False)
class Reduced:
    """The reduced ODE of one mode: SX Functions (code-generated by ``bxopt.backends.compiled``).

    rhs: (xr, p, s) -> dxr/ds; ind: (xr, p, s) -> the mode's event indicators;
    chan: (xr, p, s) -> the DAE model's channel vector (``Model.channel_names``, W from xr);
    full: (xr, p, s) -> (x, z) of the DAE model, on its constraint manifold.
    idx: positions of the reduced coordinates in q.
    """

    spec: ModelSpec
    model: Model
    idx: tuple[int, ...]
    rhs: ca.Function
    ind: ca.Function
    chan: ca.Function
    full: ca.Function

    @property
    def nxr(self) -> int:
        return 2 * len(self.idx) + 2


@lru_cache(maxsize=32)
def build_reduced(spec: ModelSpec) -> Reduced:
    """The reduced ODE of ``spec`` (its DAE model built by AD, then projected)."""
    if spec.mode == "compliant":
        raise ValueError("the reduced ODE covers the rigid modes (free, slide, walls), not 'compliant' "
                         "(a stiff penalty contact: use the DAE)")
    model = build_model(spec)
    nq, nz = model.nq, model.nz
    k = nz - nq - N_BASE
    idx = coordinates(spec)
    n = len(idx)
    P = Sym(model.names)
    phi, dphi = ca.SX.sym("phi", n), ca.SX.sym("dphi", n)
    W = ca.SX.sym("W", 2)
    s = ca.SX.sym("s")
    q = _q_of(spec, P, phi, s)
    J = ca.jacobian(q, phi)
    v = ca.mtimes(J, dphi) + ca.jacobian(q, s) / P.T
    c = ca.jtimes(v, phi, dphi) + ca.jacobian(v, s) / P.T
    xf = ca.vertcat(q, v)
    # ---- the reduced KKT system, linear in w = [phidd, lam_c]
    phidd, lam_c = ca.SX.sym("phidd", n), ca.SX.sym("lam_c", k)
    lam_b = ca.SX.sym("lam_b", N_BASE)
    a = ca.mtimes(J, phidd) + c
    alg = model.dae(s, xf, ca.vertcat(a, lam_b, lam_c), P.vec, ca.SX(0, 1))[1]
    alg0 = ca.substitute(alg, lam_b, ca.SX.zeros(N_BASE))
    E = ca.vertcat(ca.mtimes(J.T, alg0[0:nq]), alg0[nq + N_BASE:])
    w = ca.vertcat(phidd, lam_c)
    A = ca.jacobian(E, w)
    b = ca.substitute(E, w, ca.SX.zeros(n + k))
    Lf, Df = ldl(A[0:n, 0:n])
    y_b = ldl_solve(Lf, Df, -b[0:n])
    if k:
        B = A[0:n, n:]
        Gr = A[n:, 0:n]
        Y_B = ca.horzcat(*[ldl_solve(Lf, Df, B[:, j]) for j in range(k)])
        lam_sol = _small_solve(ca.mtimes(Gr, Y_B), b[n:] + ca.mtimes(Gr, y_b))
        phidd_sol = y_b - ca.mtimes(Y_B, lam_sol)
    else:
        lam_sol = ca.SX(0, 1)
        phidd_sol = y_b
    a_sol = ca.substitute(a, phidd, phidd_sol)
    # ---- base multipliers from the base-coordinate rows of M a - G^T lam - rhs = 0
    dep = [i for i in range(nq) if i not in idx]
    rows = ca.substitute(ca.substitute(alg[0:nq], phidd, phidd_sol), lam_c, lam_sol)
    rows = ca.vertcat(*[rows[i] for i in dep])
    Ab = ca.jacobian(rows, lam_b)
    bb = ca.substitute(rows, lam_b, ca.SX.zeros(N_BASE))
    lam_b_sol = ca.solve(Ab, -bb)          # constant in the side plane: CasADi folds it
    z = ca.vertcat(a_sol, lam_b_sol, lam_sol)
    # ---- outputs through the DAE model's own Functions
    y = model.out(xf, z, P.vec, s, W)
    ch = model.channel_names
    xr = ca.vertcat(phi, dphi, W)
    xdot = P.T * ca.vertcat(dphi, phidd_sol, y[ch.index("P_diss")], y[ch.index("P_in")])
    ind = model.indicator_xz(xf, z, P.vec, s) if model.events else ca.SX(0, 1)
    return Reduced(
        spec=spec, model=model, idx=idx,
        rhs=ca.Function("rhs", [xr, P.vec, s], [ca.cse(xdot)], ["xr", "p", "s"], ["xrdot"]),
        ind=ca.Function("ind", [xr, P.vec, s], [ca.cse(ca.densify(ind))], ["xr", "p", "s"], ["e"]),
        chan=ca.Function("chan", [xr, P.vec, s], [ca.cse(ca.densify(y))], ["xr", "p", "s"], ["y"]),
        full=ca.Function("full", [xr, P.vec, s], [ca.cse(ca.densify(xf)), ca.cse(ca.densify(z))],
                         ["xr", "p", "s"], ["x", "z"]))


# --------------------------------------------------------------------------- the joint-ode formulation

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
NX = 8        # [phi, dphi]
NW = 2        # [W_diss, W_in]
#: The default spec of ``build_joint_ode`` (linear joints, half-sine finger, free mode).
FREE_XY = ModelSpec()


def supports(spec: ModelSpec) -> bool:
    """True for the specs the joint-angle ODE covers: the free side-plane chain."""
    return spec.plane == "XY" and spec.mode == "free"


@dataclass(frozen=True, eq=False)
class JointODE:
    """The joint-ode formulation's view of the free side-plane ``Reduced``: CasADi
    Functions only (pickles, ships to workers).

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
    reduced: Reduced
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


@lru_cache(maxsize=32)
def build_joint_ode(spec: ModelSpec = FREE_XY) -> JointODE:
    """The joint-angle ODE of a free-mode side-plane spec (cached per spec): the
    ``Reduced`` ODE of that mode (no contact constraint, so no multiplier of its own)
    with the works in its state; ode, power, to_full and z_full are views of it."""
    if not supports(spec):
        raise ValueError(f"the joint-angle ODE covers the free side-plane chain only (mode 'free', plane "
                         f"'XY'), got mode {spec.mode!r}, plane {spec.plane!r}")
    red = build_reduced(spec)
    names = tuple(red.model.names)
    x = ca.SX.sym("x", NX)
    p = ca.SX.sym("p", len(names))
    s = ca.SX.sym("s")
    xw = ca.vertcat(x, ca.SX.zeros(NW))
    dxw = red.rhs(xw, p, s)
    ch = red.model.channel_names
    y = red.chan(xw, p, s)
    xf, z = red.full(xw, p, s)
    pw = ca.vertcat(y[ch.index("P_diss")], y[ch.index("P_in")])
    return JointODE(
        spec=spec, names=names, reduced=red,
        ode=ca.Function("joint_ode", [x, p, s], [ca.cse(dxw[0:NX])], ["x", "p", "s"], ["xdot"]),
        power=ca.Function("joint_power", [x, p, s], [ca.cse(pw)], ["x", "p", "s"], ["P"]),
        rhs=red.rhs,
        to_full=ca.Function("to_full", [x, p, s], [ca.cse(xf)], ["x", "p", "s"], ["x_full"]),
        z_full=ca.Function("z_full", [x, p, s], [ca.cse(z)], ["x", "p", "s"], ["z"]))


@lru_cache(maxsize=256)
def _integrator(jo: JointODE, grid, reltol, abstol, max_steps, jit, method):
    xw = ca.SX.sym("xr", NX + NW)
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
    """``bxopt.backends.idas.integrate``'s contract, by the joint-angle ODE of ``model``'s spec.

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
