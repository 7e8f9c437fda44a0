"""Resting start postures: the bird in static equilibrium on the pallet at a phase's start.

``initial = "rest"`` in a phase asks for the joint angles at which the bird, at rest on
the pallet held at its start angle, is in static equilibrium under the joint springs,
gravity, the shackle (the pinned toe) and, where the body lies on the surface, the
rigid contact. Two steps, both on the model's own Functions:

1. the stable equilibrium the potential's descent from the joints' rest angles reaches: a
   local minimum of V(phi) (gravity and springs, ``Model.mech`` on the reduced coordinates'
   configuration q(phi), ``bxopt.model.joint_ode``) by IPOPT; with rigid contact subject to
   gap >= 0 and reached first in proximal steps of bounded length (``_settle``: implicit
   Euler on the gradient flow) so that IPOPT's long first steps cannot jump to a far
   minimum (measured on the 200 birds of ``studies/bird_population.py``, lying on the 30
   deg pallet: before, 14 found no posture, the free equations polished by Newton on the
   surface, and once that was mended IPOPT alone took 6 birds to minima 190 to 2800 deg
   from the rest angles, postures no bird takes; with the steps all 200 lie within 50-110
   deg of them, and the 184 whose earlier posture was plausible keep it to 1e-9 rad);
2. the root of the mode's reduced equations of motion at zero joint rates, phidd(phi) =
   0, by CasADi's Newton rootfinder (|phidd| < 1e-12 rad/s^2): from the minimum in the
   free mode; where the free minimum lies on the surface (gap bound active) the free
   equations have no root there and the root is the slide mode's ("the body lies on the
   surface"; its normal force must press, N >= 0), by Newton from the free minimum, then
   the minimization on the flattened body's constraints and Newton again from there. In the
   slide mode they include the contact constraints through their Baumgarte-stabilized
   acceleration equations (alpha^2 C = 0 at rest), so the root lies on the surface.

Each minimization (a settling step, the final descent, the one on the surface) is first
solved by Newton on its KKT equations (``_Kkt``: the stationary point without the surface
bound, or on it with the bound's multiplier, where the hint of the previous step says the
bound is active), accepted only where it is a strict local minimum satisfying the bound
and the multiplier's sign; IPOPT solves it where Newton fails or is not accepted. Measured on
the 200 birds of ``studies/bird_population.py``: every one of their 2700 minimizations was
Newton's, the postures equal IPOPT's to 1.1e-14 rad, in 7 ms a bird instead of 28.5 (IPOPT's
fixed cost of ~2 ms a solve, for 4 unknowns, against ~0.3 ms of Newton).

(A Newton continuation in gravity alone from the rest angles meets a fold on the 30 deg
pallet: with the thesis's weak springs the legs give way, the equilibrium branch near
the rest angles ends, and the bird settles into a different posture; the minimization
finds that one.) The compiled engine's and the DAE's models share these equations.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import InputError
from ..model.side import ModelSpec

#: Newton tolerance on the joint accelerations, rad/s^2 (the issue's residual: < 1e-10).
REST_ABSTOL = 1e-12
#: Newton also stops when a step moves no angle more than this, rad: on stiff postures
#: (d(phidd)/dphi ~ 1e4 1/s^2) round-off keeps |phidd| near 1e-12 out of reach, and
#: CasADi's default 1e-12 stopped it at 1e-8 rad/s^2; 1e-14 leaves |phidd| <~ 1e-10.
REST_STEPTOL = 1e-14
#: The settling's first step (rad): a proximal step of the descent moves no joint angle
#: more than about twice this (else it is retaken smaller).
SETTLE_STEP = 0.25
#: rho's factor after each accepted step (the steps grow as the descent goes on).
SETTLE_RELAX = 0.25
#: The settling stops when a step moves no angle more than this (rad), or after
#: SETTLE_MAX steps; the unregularized minimum follows from there.
SETTLE_DONE = 1e-3
SETTLE_MAX = 200
#: The free minimum's gap (m) at or below which the surface bound counts as active (IPOPT
#: stops up to ~1e-8 m inside a bound; a free equilibrium clear of the surface has a gap
#: of millimetres).
SURFACE_ACTIVE = 1e-7
#: Newton iterations a minimization gets without the surface bound before the bounded try
#: (from a nearby minimum it converges in ~6).
KKT_OPEN_ITER = 10


@dataclass(frozen=True)
class Posture:
    """A resting posture: the mode's reduced coordinates phi (rad; the side plane's four
    joint angles, the plan view's beta1, beta4), the mode, the largest |phidd| there
    (rad/s^2), the body's gap to the surface (m) and the contact normal force (N)."""

    phi: tuple[float, ...]
    mode: str
    residual: float
    gap: float
    normal_force: float

    def angles(self) -> tuple[float, float, float, float]:
        """The four angles a model's ``init`` takes (the plan view: [beta1, 0, 0, beta4])."""
        if len(self.phi) == 2:
            return (self.phi[0], 0.0, 0.0, self.phi[1])
        return tuple(self.phi)  # type: ignore[return-value]


@lru_cache(maxsize=32)
def _solvers(spec: ModelSpec):
    """(IPOPT minimizer of V + rho/2 |phi - anchor|^2, rootfinder of phidd = 0, phidd
    Function, n, gradient of V, the minimization's Newton ``_Kkt``) of a mode."""
    from ..model.joint_ode import build_reduced

    red = build_reduced(spec)
    m = red.model
    n = len(red.idx)
    phi = ca.SX.sym("phi", n)
    p = ca.SX.sym("p", len(m.names))
    xr = ca.vertcat(phi, ca.SX.zeros(n + 2))
    T = p[m.names.index("T")]
    acc = red.rhs(xr, p, 0.0)[n:2 * n] / T
    g = ca.Function("rest_g", [phi, p], [acc])
    rf = ca.rootfinder("rest", "newton", g, {"abstol": REST_ABSTOL, "abstolStep": REST_STEPTOL, "max_iter": 60,
                                             "error_on_fail": True})
    x = red.full(xr, p, 0.0)[0]
    _, _, C, _, _, V, gap = m.mech(x, p, 0.0)
    cons = C[5:] if spec.mode != "free" else gap
    anchor, rho = ca.SX.sym("anchor", n), ca.SX.sym("rho")
    f = V + 0.5 * rho * ca.sumsqr(phi - anchor)
    nlp = ca.nlpsol("rest_min", "ipopt", {"x": phi, "p": ca.vertcat(p, anchor, rho), "f": f, "g": cons},
                    {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                     "ipopt.max_iter": 500})
    grad = ca.Function("rest_grad", [phi, p], [ca.gradient(V, phi)])
    return nlp, rf, g, n, grad, _Kkt(phi, ca.vertcat(p, anchor, rho), f, cons, spec.mode == "free")


class _Kkt:
    """Newton on the KKT equations of min f(phi) subject to the mode's constraints (free:
    gap >= 0, slide: C = 0): ``minimum(x, par, bounded, on_first)`` -> the strict local
    minimum Newton reaches from x, or None (it failed, or reached no minimum that satisfies
    the bound and the multiplier's sign: the caller then asks IPOPT)."""

    def __init__(self, phi, par, f, cons, free: bool) -> None:
        n, k = phi.numel(), cons.numel()
        lam = ca.SX.sym("lam", k)
        L = f - ca.dot(lam, cons)
        opts = {"abstol": REST_ABSTOL, "abstolStep": REST_STEPTOL, "max_iter": 30, "error_on_fail": False}
        self.free, self.n, self.k = free, n, k
        # without the bound Newton gets KKT_OPEN_ITER iterations: from a step whose minimum lies
        # beyond the surface it wanders (18-30 iterations measured) before the bounded try
        self.open = ca.rootfinder("rest_kkt_u", "newton", ca.Function("ku", [phi, par], [ca.gradient(f, phi)]),
                                  dict(opts, max_iter=KKT_OPEN_ITER))
        z = ca.vertcat(phi, lam)
        self.on = ca.rootfinder("rest_kkt_c", "newton",
                                ca.Function("kc", [z, par], [ca.vertcat(ca.gradient(L, phi), cons)]), opts)
        # one input and one output ([phi; lam; par] -> [vec(H); vec(J); C]): CasADi's conversions
        # of each numpy argument and result cost more than the evaluation (106 against 45 us)
        self.check = ca.Function("rest_kkt_check", [ca.vertcat(phi, lam, par)],
                                 [ca.vertcat(ca.vec(ca.hessian(L, phi)[0]), ca.vec(ca.jacobian(cons, phi)), cons)])

    def minimum(self, x: np.ndarray, par: np.ndarray, bounded: bool,
                on_first: bool = False) -> tuple[np.ndarray, float, bool] | None:
        """(phi, the first constraint's value, whether it lies on the constraints) of the
        minimum, or None; ``on_first``: try it on the bound first (the last one lay there)."""
        ways = ["open", "on"] if bounded else ["open"]
        if not self.free:
            ways = ["on"]
        elif on_first and bounded:
            ways.reverse()
        for way in ways:
            if way == "open":
                phi, lam = np.asarray(self.open(x, par)).ravel(), np.zeros(self.k)
                ok = self.open.stats()["success"]
            else:
                z = np.asarray(self.on(np.concatenate([x, np.zeros(self.k)]), par)).ravel()
                phi, lam, ok = z[:self.n], z[self.n:], self.on.stats()["success"]
            if not ok:
                continue
            n, k = self.n, self.k
            v = np.asarray(self.check(np.concatenate([phi, lam, par]))).ravel()
            H = v[:n * n].reshape(n, n, order="F")
            J, c = v[n * n:n * n + k * n].reshape(k, n, order="F"), v[n * n + k * n:]
            if way == "open":
                if (bounded and c[0] < 0) or np.linalg.eigvalsh(H).min() <= 0:
                    continue
            else:
                if self.free and lam[0] < 0:       # the bound gap >= 0 would pull
                    continue
                _, sv, vt = np.linalg.svd(J)
                Z = vt[int(np.sum(sv > 1e-12 * max(float(sv.max()), 1.0))):].T      # the constraints' tangents
                if Z.size and np.linalg.eigvalsh(Z.T @ H @ Z).min() <= 0:
                    continue
            return phi, float(c[0]), way == "on"
        return None


def rest_rootfinder(spec: ModelSpec) -> ca.Function:
    """The mode's Newton rootfinder of the equations at rest, (guess, p) -> phi (the
    posture's reduced coordinates, rad; differentiable in p by the implicit-function
    theorem: ``bxopt.gradients`` starts a run from it)."""
    return _solvers(spec)[1]


def rest_coordinates(spec: ModelSpec) -> tuple[int, ...]:
    """Positions in q of the posture's reduced coordinates (phi1..phi4, or beta1, beta4)."""
    from ..model.joint_ode import coordinates

    return coordinates(spec)


def _state(spec: ModelSpec, p: np.ndarray, phi: np.ndarray) -> tuple[float, float, float]:
    """(max |phidd|, gap, N) at the posture phi with zero rates."""
    from ..model.joint_ode import build_reduced

    _, _, g, n, _, _ = _solvers(spec)
    red = build_reduced(spec)
    xr = np.concatenate([phi, np.zeros(n + 2)])
    res = float(np.max(np.abs(np.asarray(g(phi, p)))))
    ch = red.model.channel_names
    y = np.asarray(red.chan(xr, p, 0.0)).ravel()
    return res, float(y[ch.index("gap")]), float(y[ch.index("N")])


def _solve(spec: ModelSpec, p: np.ndarray, guess: np.ndarray, bounded: bool) -> np.ndarray:
    """Minimize V from the guess (gap >= 0 when ``bounded``, the mode's contact
    constraints in slide), then polish the root of phidd = 0 (raises RuntimeError); with
    the surface bound, the descent is settled first (``_settle``)."""
    nlp, rf, _, n, grad, kkt = _solvers(spec)
    if spec.mode == "free":
        kw = {"lbg": 0.0 if bounded else -np.inf, "ubg": np.inf}
    else:
        kw = {"lbg": 0.0, "ubg": 0.0}

    x0 = np.asarray(guess, dtype=float)
    last = {"on": False}                 # where the last minimum lay: the next one is tried there first

    def solve(x, rho):
        par = np.concatenate([p, x, [rho]])
        hit = kkt.minimum(x, par, bounded, last["on"])
        if hit is not None:
            last["on"] = hit[2]
            return {"x": hit[0], "g": hit[1]}
        r = nlp(x0=x, p=par, **kw)
        if not nlp.stats()["success"]:
            raise RuntimeError(nlp.stats()["return_status"])
        return r

    if spec.mode == "free" and bounded:
        # towards the surface: follow the potential's descent from the guess in bounded
        # steps first (IPOPT's long first steps may jump to a far minimum)
        x0 = _settle(solve, x0, rho=float(np.linalg.norm(np.asarray(grad(x0, p)))) / SETTLE_STEP)
    r = solve(x0, 0.0)
    x = np.asarray(r["x"]).ravel()
    if spec.mode == "free" and bounded and float(r["g"]) <= SURFACE_ACTIVE:
        # the minimum lies on the surface: the free chain has no equilibrium there (the
        # surface holds it up), so no Newton polish of the free equations; the slide
        # step polishes it on the surface
        return x
    return np.asarray(rf(x, p)).ravel()


def _settle(solve, x: np.ndarray, rho: float) -> np.ndarray:
    """Proximal steps of the potential's descent from x (implicit Euler on the gradient
    flow: each step minimizes V + rho/2 |phi - phi_k|^2), every step moving no angle more
    than ~2 SETTLE_STEP (rho raised and the step retaken otherwise, or when IPOPT does not
    converge), rho halved after
    each step, until a step moves no angle more than SETTLE_DONE."""
    for _ in range(SETTLE_MAX):
        if rho <= 0.0:
            break
        try:
            x_new = np.asarray(solve(x, rho)["x"]).ravel()
        except RuntimeError:                     # IPOPT did not converge: a shorter step
            rho *= 4.0
            continue
        step = float(np.max(np.abs(x_new - x)))
        if step > 2.0 * SETTLE_STEP:
            rho *= 4.0
            continue
        x = x_new
        if step < SETTLE_DONE:
            break
        rho *= SETTLE_RELAX
    return x


def rest_posture(specs: dict[str, ModelSpec], p: np.ndarray, guess, contact: str, where: str) -> Posture:
    """The resting posture of a phase. specs: the phase's ModelSpec per mode ("free" and,
    with rigid contact, "slide"); p: its parameter vector with the pallet at rest (SI);
    guess: the joint rest angles (the reduced coordinates, rad); contact: the phase's
    contact model; where: the field to name in an error (``phase[k].initial``)."""
    if contact == "compliant":
        raise InputError(where, 'initial = "rest" needs contact "none" or "rigid" (the compliant contact has '
                                "no reduced equations)")
    guess = np.asarray(guess, dtype=float)
    try:
        phi = _solve(specs["free"], p, guess, bounded=contact == "rigid")
    except RuntimeError as e:
        raise InputError(where, f"no resting posture found (free chain: {e}); give phi_deg instead") from None
    res, gap, _ = _state(specs["free"], p, phi)
    if contact == "none" or gap >= -1e-12 and "slide" not in specs:
        if gap < -1e-12 and contact != "none":
            raise InputError(where, f"the resting posture puts the body {-gap * 1e3:.3g} mm inside the surface")
        return Posture(tuple(phi), "free", res, gap, 0.0)
    if gap > 1e-9:
        return Posture(tuple(phi), "free", res, gap, 0.0)
    try:
        try:        # the slide equilibrium near the free minimum on the surface: Newton from it
            phi = np.asarray(_solvers(specs["slide"])[1](phi, p)).ravel()
        except RuntimeError:
            pass
        # then the minimum on the surface's constraints from there (C = 0 to round-off)
        phs = _solve(specs["slide"], p, phi, bounded=True)
    except RuntimeError as e:
        raise InputError(where, f"no resting posture found (body on the surface: {e}); give phi_deg instead") from None
    res, gap, N = _state(specs["slide"], p, phs)
    if N < 0:
        raise InputError(where, f"no resting posture found: lying on the surface the body would pull on it "
                                f"(N = {N:.3g} N); give phi_deg instead")
    return Posture(tuple(phs), "slide", res, gap, N)
