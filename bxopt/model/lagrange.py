"""Generic assembly of a constrained Lagrange DAE from energies (both planes use it).

Given symbolic T(q, qd, t), V(q, t), a Rayleigh function Dr(qd), applied generalized
forces Q (which may depend linearly on the multipliers, as friction does) and the
mode's constraints C(q, t), build by AD

    M qdd - G^T lam = Q - dV/dq - dDr/dqd + dT/dq - (d/dq dT/dqd) qd - d/dt dT/dqd
    Cdd + 2 alpha Cd + alpha^2 C = 0

(index 1 with Baumgarte stabilization; z = [qdd, lam]) and wrap it in Functions:
the IDAS DAE in normalized time s (physical phase-local time t = t_off + T s), the
exact z from x, the mechanics used by impact maps, event indicators and the output
channels.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca

from .channels import CHANNELS


class Sym:
    """Named symbols of the parameter vector p, accessed as attributes."""

    def __init__(self, names):
        self.names = tuple(names)
        self.vec = ca.SX.sym("p", len(names))
        for j, n in enumerate(names):
            setattr(self, n, self.vec[j])

    def __getitem__(self, n):
        return getattr(self, n)


@dataclass
class Terms:
    """What a plane's model contributes; all CasADi SX in q, v, s, p (and lam, a)."""

    q: ca.SX
    v: ca.SX
    s: ca.SX
    P: Sym
    T: ca.SX
    V: ca.SX
    Dr: ca.SX
    Q: ca.SX
    C: ca.SX
    lam: ca.SX
    a: ca.SX
    P_in: ca.SX
    P_diss: ca.SX
    init: ca.Function
    channels: dict
    gap: ca.SX
    indicators: list = field(default_factory=list)
    events: tuple = ()
    normal_index: int | None = None
    moment_index: int | None = None


@dataclass(frozen=True, eq=False)
class Model:
    """A built model: CasADi Functions only, so it pickles and ships to workers.

    dae: (t=s, x, z, p, u) -> (ode, alg, quad) in normalized time s (x = [q, qd], z = [qdd, lam]).
    init: (phi, dphi, p) -> x at s = 0 on the constraint manifold (position and velocity).
    z_init: (x, p, s) -> z solving the (linear in z) algebraic equations.
    out: (x, z, p, s, W) -> channel values (``channel_names`` order), W = [W_diss, W_in].
    resid: (x, p, s) -> (C, Cd), constraint residuals.
    mech: (x, p, s) -> (M, G, C, Ct, T, V, gap) for impact maps and projections.
    indicator: (x, p, s) -> event indicators of this mode (a touch-down's gap in m, a
        release's normal force in N); an event fires when one turns negative.
    indicator_xz: (x, z, p, s) -> the same indicators given z (SX; for formulations that
        compute z their own way, ``bxopt.model.joint_ode``).
    events: per indicator, (kind, target mode): "touchdown" or "release".
    normal_index, moment_index: positions in lam of this mode's contact normal force
        and patch moment (None when absent).
    """

    spec: object
    names: tuple[str, ...]
    nq: int
    nz: int
    dae: ca.Function
    init: ca.Function
    z_init: ca.Function
    out: ca.Function
    resid: ca.Function
    mech: ca.Function
    indicator: ca.Function
    channel_names: tuple[str, ...]
    events: tuple = ()
    normal_index: int | None = None
    moment_index: int | None = None
    indicator_xz: ca.Function | None = None

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in p."""
        return self.names.index(name)

    @property
    def nx(self) -> int:
        return 2 * self.nq

    def integrator(self, grid: tuple[float, ...], reltol: float, abstol: float,
                   max_steps: int = 20000, jit: bool = False, calc_ic: bool = True) -> ca.Function:
        """An IDAS integrator over the normalized grid (cached per grid and tolerances).

        jit: compile the integrator's functions with the system C compiler (about 1.3 s
        per distinct grid, then ~4x faster runs; worth it for batches on one grid).
        calc_ic: let IDACalcIC refine the initial z and x' (False trusts the given z0)."""
        return _integrator(self, tuple(grid), float(reltol), float(abstol), int(max_steps), bool(jit),
                           bool(calc_ic))


@lru_cache(maxsize=256)
def _integrator(model: Model, grid, reltol, abstol, max_steps, jit=False, calc_ic=True):
    opts = dict(reltol=reltol, abstol=abstol, max_num_steps=max_steps, calc_ic=calc_ic,
                suppress_algebraic=True, linear_solver="csparse", ad_weight=0,
                disable_internal_warnings=True)
    if jit:
        opts.update(jit=True, compiler="shell", jit_options=dict(flags=["-O2"], verbose=False),
                    jit_cleanup=True)
        with in_jit_directory():
            return ca.integrator("idas", "idas", model.dae, grid[0], list(grid[1:]), opts)
    return ca.integrator("idas", "idas", model.dae, grid[0], list(grid[1:]), opts)


@contextmanager
def in_jit_directory():
    """Run CasADi's jit compilation in a directory under the system's temp dir: it writes
    its temporary C files to the working directory (CasADi 3.8 has no option for it)."""
    import os
    import tempfile

    d = os.path.join(tempfile.gettempdir(), "bxopt-jit")
    os.makedirs(d, exist_ok=True)
    cwd = os.getcwd()
    os.chdir(d)
    try:
        yield
    finally:
        os.chdir(cwd)


def ddt_factory(q, v, s, T):
    """d/dt along (q, v) with the rheonomic part, physical time t = t_off + T s."""
    def ddt(e):
        return ca.jtimes(e, q, v) + ca.jacobian(e, s) / T
    return ddt


def assemble(spec, tm: Terms) -> Model:
    """The DAE and Functions of a model from its terms."""
    q, v, s, P, lam, a = tm.q, tm.v, tm.s, tm.P, tm.lam, tm.a
    nq = q.shape[0]
    G = ca.jacobian(tm.C, q)
    ddt = ddt_factory(q, v, s, P.T)
    Cd = ddt(tm.C)
    pm = ca.gradient(tm.T, v)
    M = ca.jacobian(pm, v)
    rhs = tm.Q - ca.gradient(tm.V, q) - ca.gradient(tm.Dr, v) + ca.gradient(tm.T, q) \
        - ca.mtimes(ca.jacobian(pm, q), v) - ca.jacobian(pm, s) / P.T
    Cdd = ca.mtimes(ca.jacobian(Cd, q), v) + ca.mtimes(ca.jacobian(Cd, v), a) + ca.jacobian(Cd, s) / P.T
    alg = ca.vertcat(ca.mtimes(M, a) - ca.mtimes(G.T, lam) - rhs,
                     Cdd + 2 * P.alpha * Cd + P.alpha ** 2 * tm.C)
    x = ca.vertcat(q, v)
    z = ca.vertcat(a, lam)
    dae = ca.Function("dae", [s, x, z, P.vec, ca.SX(0, 1)],
                      [P.T * ca.vertcat(v, a), alg, P.T * ca.vertcat(tm.P_diss, tm.P_in), ca.SX(0, 1)],
                      ca.dyn_in(), ca.dyn_out())
    # z from x: the algebraic equations are linear in z
    Az = ca.jacobian(alg, z)
    bz = ca.substitute(alg, z, ca.DM.zeros(z.shape[0]))
    parts = ca.Function("zparts", [x, P.vec, s], [Az, bz])
    xm, pmx, sm = ca.MX.sym("x", x.shape[0]), ca.MX.sym("p", P.vec.shape[0]), ca.MX.sym("s")
    Azm, bzm = parts(xm, pmx, sm)
    zx = ca.solve(Azm, -bzm)
    z_init = ca.Function("z_init", [xm, pmx, sm], [zx], ["x", "p", "s"], ["z"])
    ind = ca.Function("ind_sx", [x, z, P.vec, s], [ca.vertcat(*tm.indicators) if tm.indicators else ca.SX(0, 1)])
    indicator = ca.Function("indicator", [xm, pmx, sm], [ind(xm, zx, pmx, sm)], ["x", "p", "s"], ["e"])
    Ct = ca.jacobian(tm.C, s) / P.T
    mech = ca.Function("mech", [x, P.vec, s], [M, G, tm.C, Ct, tm.T, tm.V, tm.gap],
                       ["x", "p", "s"], ["M", "G", "C", "Ct", "T", "V", "gap"])
    W = ca.SX.sym("W", 2)
    vals = dict(tm.channels)
    vals["W_diss"], vals["W_in"] = W[0], W[1]
    vals["C_res"], vals["Cd_res"] = ca.norm_inf(tm.C), ca.norm_inf(Cd)
    missing = [n for n in CHANNELS if n not in vals]
    assert not missing, missing
    out = ca.Function("out", [x, z, P.vec, s, W], [ca.vertcat(*[vals[n] for n in CHANNELS])],
                      ["x", "z", "p", "s", "W"], ["y"])
    resid = ca.Function("resid", [x, P.vec, s], [tm.C, Cd], ["x", "p", "s"], ["C", "Cd"])
    return Model(spec=spec, names=P.names, nq=nq, nz=nq + lam.shape[0], dae=dae, init=tm.init, z_init=z_init,
                 out=out, resid=resid, mech=mech, indicator=indicator, channel_names=tuple(CHANNELS),
                 events=tuple(tm.events), normal_index=tm.normal_index, moment_index=tm.moment_index,
                 indicator_xz=ind)


def init_from_angles(q, v, s, P, q0_of, Cd_free, indep: list[int], dep: list[int], n_angles: int):
    """init Function: q0 from joint angles (``q0_of(angles)``) and the dependent rates
    from the velocity constraints Cd_free = 0 (linear in v), given independent rates."""
    ang = ca.SX.sym("phi0", n_angles)
    rates = ca.SX.sym("dphi0", n_angles)
    q0 = q0_of(ang)
    vq = ca.SX.sym("vq", q.shape[0])
    Cd0 = ca.substitute(ca.substitute(ca.substitute(Cd_free, v, vq), q, q0), s, 0)
    vsub = ca.SX.zeros(q.shape[0])
    for j, i in enumerate(indep):
        vsub[i] = rates[j]
    vdep = ca.SX.sym("vdep", len(dep))
    for j, i in enumerate(dep):
        vsub[i] = vdep[j]
    r = ca.substitute(Cd0, vq, vsub)
    A = ca.jacobian(r, vdep)
    b = ca.substitute(r, vdep, ca.SX.zeros(len(dep)))
    v0 = ca.substitute(vsub, vdep, ca.solve(A, -b))
    return ca.Function("init", [ang, rates, P.vec], [ca.vertcat(q0, v0)], ["phi", "dphi", "p"], ["x0"])
