"""The transition maps of the hybrid runs as CasADi Functions of (x, p, s): one source.

Every map is built from a mode's ``mech`` Function (``bxopt.model.lagrange.Model``: M, G, C, Ct,
T, V, gap at a state), so the side-plane modes (free, slide) and the plan-view modes of
SF-2a (free, wall_left, wall_right) share them: a touch-down onto the shackle surface and
a contact with a sidewall are the same maps on their constraint sets.

touch-down (and wall contact) = ``flatten`` then ``impact``:
  flatten: the configuration y nearest to the pre-event q- on the new mode's constraint
      set in the kinetic-energy metric M0 = M(q-) at the pre-event state: the KKT system
      M0 (y - q-) + G(y)^T mu = 0, C(y) = 0 solved by Newton (``ca.rootfinder``, full
      Jacobian, the curvature of C included, so it converges quadratically also far from
      flat); the velocity is kept.
  impact: perfectly plastic, M (v+ - v-) = G^T Lam, G v+ + dC/dt = 0 (a KKT solve).
release: the mode changes, the state map is the identity (``release``).
phase-to-phase starts (``bxopt.simulate``): ``corotation`` (a change of the pallet's rate
  superposed as a rigid rotation about O), ``plan_start`` (XY -> SF-2a: the side-plane
  chain projected on the horizontal), then ``flatten`` (contact modes) and ``impact`` of
  the new phase's mode.

The compiled engine's ``csrc/transition.c`` performs the same Newton iteration on the
generated code of ``flatten_system`` (the residual and its Jacobian come from here) and
the same impact solve; tests/test_transitions.py checks it against these Functions to
1e-12. The Functions are differentiable (the rootfinder by the implicit function
theorem); their Jacobians are tested against central differences.

Functions are cached per ``ModelSpec`` (a value), bounded.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import TransitionError
from ..model.lagrange import Model

#: Newton tolerance of the flattening (max |residual| of the KKT system, or max |step|,
#: m / rad), and its iteration limit. Far below the integrator's tolerances; reachable
#: in double precision (the residual's terms are O(1) kg m).
PROJECTION_TOL = 1e-13
PROJECTION_MAXIT = 100


def flatten_system(model) -> ca.Function:
    """(w, x, p, s) -> (r, J): the flattening's KKT residual r(w) at w = [y; mu] (nq + nc)
    for the pre-event state x, and its Jacobian dr/dw (dense), SX."""
    return _flatten_system(model.spec, model)


def flatten(model) -> ca.Function:
    """(x, p, s) -> xf: x with its configuration replaced by the nearest point of the mode's
    constraint set (Newton from y = q-, mu = 0); raises RuntimeError if Newton fails."""
    return _flatten(model.spec, model)


def impact(model) -> ca.Function:
    """(x, p, s) -> (xp, Lam): the plastic impact onto the mode's constraints at x
    (velocity v+ with G v+ + Ct = 0; Lam the impulses of every constraint, N s)."""
    return _impact(model.spec, model)


def touchdown(model) -> ca.Function:
    """(x, p, s) -> (xf, xp, Lam, tv): flatten then impact; tv = [T-, V-, T+, V+] (J): the
    kinetic and potential energies before (at x) and after (at xp)."""
    return _touchdown(model.spec, model)


def release(model) -> ca.Function:
    """(x, p, s) -> x: a release changes the mode only (identity on the state)."""
    nx = 2 * model.nq
    x, p, s = ca.SX.sym("x", nx), ca.SX.sym("p", len(model.names)), ca.SX.sym("s")
    return ca.Function("release", [x, p, s], [x], ["x", "p", "s"], ["x_new"])


@lru_cache(maxsize=8)
def corotation(nq: int) -> ca.Function:
    """(x, dw) -> x with a rigid rotation of rate dw (rad/s) about the pivot O added to an
    XY state: the toe, the body centre and phi_e turn with it (the joint angles, relative
    to the shackle, keep their rates)."""
    x, dw = ca.SX.sym("x", 2 * nq), ca.SX.sym("dw")
    y = [x[i] for i in range(2 * nq)]
    for i in (0, 2):
        y[nq + i] = x[nq + i] - dw * x[i + 1]
        y[nq + i + 1] = x[nq + i + 1] + dw * x[i]
    y[nq + 7] = x[nq + 7] + dw
    return ca.Function("corotation", [x, dw], [ca.vertcat(*y)], ["x", "dw"], ["x_new"])


@lru_cache(maxsize=8)
def plan_start(nq: int, nq_side: int) -> ca.Function:
    """(xi, x_side, yaw) -> x0 of the plan-view (SF-2a) model: xi is its state at straight
    joint angles and rest (its ``init`` at zero angles and rates: the side-plane chain
    projected on the horizontal, the lengths L_t, L_b in p); the horizontal velocities of
    the toe and the body centre of the side-plane state x_side are kept along the pallet's
    direction yaw (rad)."""
    xi, xs, yaw = ca.SX.sym("xi", 2 * nq), ca.SX.sym("x_side", 2 * nq_side), ca.SX.sym("yaw")
    u = ca.vertcat(ca.cos(yaw), ca.sin(yaw))
    y = [xi[i] for i in range(2 * nq)]
    for k in range(2):
        y[nq + k] = xs[nq_side] * u[k]              # the toe's horizontal velocity
        y[nq + 2 + k] = xs[nq_side + 2] * u[k]      # the body centre's
    return ca.Function("plan_start", [xi, xs, yaw], [ca.vertcat(*y)], ["xi", "x_side", "yaw"], ["x0"])


# --------------------------------------------------------------------------- numeric use


def flatten_state(model, x: np.ndarray, p: np.ndarray, s: float) -> np.ndarray:
    """``flatten`` evaluated (numpy); TransitionError if Newton does not converge."""
    f = flatten(model)
    try:
        out = f(x, p, s)
    except RuntimeError:
        r = np.asarray(flatten_system(model)(np.r_[x[:model.nq], np.zeros(_nc(model))], x, p, s)[0]).ravel()
        raise TransitionError(f"the flattening projection did not converge in {PROJECTION_MAXIT} Newton "
                              f"iterations (|r| = {np.max(np.abs(r)):.2e} at the start)") from None
    return np.asarray(out).ravel()


def impact_state(model, x: np.ndarray, p: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """``impact`` evaluated (numpy): (x after, impulses)."""
    xp, lam = impact(model)(x, p, s)
    xp, lam = np.asarray(xp).ravel(), np.asarray(lam).ravel()
    if not (np.all(np.isfinite(xp)) and np.all(np.isfinite(lam))):
        raise TransitionError("the impact's KKT matrix is singular")
    return xp, lam


def apply_impact(model, x: np.ndarray, p: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Perfectly plastic impact onto the constraints of ``model``'s mode at state x
    (``impact``; a compiled model runs the same solve in C). Returns (x with v+, Lam: the
    impulses of every constraint, N s)."""
    if isinstance(model, Model):
        return impact_state(model, x, p, s)
    return model.impact(x, p, s)


def apply_flatten(model, x: np.ndarray, p: np.ndarray, s: float) -> np.ndarray:
    """The configuration nearest to x's on ``model``'s constraint set in the kinetic-energy
    metric M(q-) (``flatten``: Newton on the KKT system; a compiled model runs the same
    iteration in C); the velocity is left as is. TransitionError if Newton does not
    converge."""
    if isinstance(model, Model):
        return flatten_state(model, x, p, s)
    return model.project(x, p, s)


def flatten_and_impact(model, x: np.ndarray, p: np.ndarray, s: float):
    """``apply_flatten`` then ``apply_impact`` at state x (``touchdown``): (x projected, x
    after the impact, impulses, (T, V) before, (T, V) after)."""
    if not isinstance(model, Model):
        return model.touchdown(x, p, s)
    xf = apply_flatten(model, x, p, s)
    xp, Lam = apply_impact(model, xf, p, s)
    pre, post = model.mech(x, p, s), model.mech(xp, p, s)
    return xf, xp, Lam, (float(pre[4]), float(pre[5])), (float(post[4]), float(post[5]))


def corotate(x: np.ndarray, dw: float) -> np.ndarray:
    """``corotation`` evaluated: a rigid rotation of rate dw (rad/s) about O added to x."""
    return np.asarray(corotation(x.size // 2)(x, dw)).ravel()


def plan_start_state(model, x_side: np.ndarray, p: np.ndarray, yaw: float) -> np.ndarray:
    """``plan_start`` (XY -> SF-2a) evaluated for the SF-2a model."""
    xi = np.asarray(model.init((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), p)).ravel()
    return np.asarray(plan_start(model.nq, x_side.size // 2)(xi, x_side, yaw)).ravel()


# --------------------------------------------------------------------------- builders


def _nc(model) -> int:
    return model.nz - model.nq


def _syms(model):
    nq = model.nq
    return (ca.SX.sym("x", 2 * nq), ca.SX.sym("p", len(model.names)), ca.SX.sym("s"))


@lru_cache(maxsize=64)
def _flatten_system(spec, model) -> ca.Function:
    nq, nc = model.nq, _nc(model)
    x, p, s = _syms(model)
    w = ca.SX.sym("w", nq + nc)
    y, mu = w[:nq], w[nq:]
    M0 = model.mech(x, p, s)[0]
    _, G, C, *_ = model.mech(ca.vertcat(y, x[nq:]), p, s)
    r = ca.vertcat(ca.mtimes(M0, y - x[:nq]) + ca.mtimes(G.T, mu), C)
    return ca.Function("flatten_system", [w, x, p, s], [r, ca.densify(ca.jacobian(r, w))],
                       ["w", "x", "p", "s"], ["r", "J"])


@lru_cache(maxsize=64)
def _flatten(spec, model) -> ca.Function:
    nq, nc = model.nq, _nc(model)
    sysf = _flatten_system(spec, model)
    w, x, p, s = (ca.SX.sym(n, sysf.size1_in(i)) for i, n in enumerate(("w", "x", "p", "s")))
    g = ca.Function("flatten_residual", [w, ca.vertcat(x, p, s)],
                    [sysf(w, x, p, s)[0]])
    rf = ca.rootfinder("flatten_newton", "newton", g,
                       {"abstol": PROJECTION_TOL, "abstolStep": PROJECTION_TOL, "max_iter": PROJECTION_MAXIT})
    xm, pm, sm = ca.MX.sym("x", 2 * nq), ca.MX.sym("p", len(model.names)), ca.MX.sym("s")
    wsol = rf(ca.vertcat(xm[:nq], ca.MX.zeros(nc)), ca.vertcat(xm, pm, sm))
    return ca.Function("flatten", [xm, pm, sm], [ca.vertcat(wsol[:nq], xm[nq:])], ["x", "p", "s"], ["xf"])


@lru_cache(maxsize=64)
def _impact(spec, model) -> ca.Function:
    nq, nc = model.nq, _nc(model)
    xm, pm, sm = ca.MX.sym("x", 2 * nq), ca.MX.sym("p", len(model.names)), ca.MX.sym("s")
    M, G, _, Ct, *_ = model.mech(xm, pm, sm)
    K = ca.blockcat([[M, -G.T], [G, ca.MX.zeros(nc, nc)]])
    sol = ca.solve(K, ca.vertcat(ca.mtimes(M, xm[nq:]), -Ct), "lapacklu")   # LU with pivoting: the KKT
    # matrix is indefinite and can be ill-conditioned (QR and LDL lose up to 1e-8 here)
    return ca.Function("impact", [xm, pm, sm], [ca.vertcat(xm[:nq], sol[:nq]), sol[nq:]],
                       ["x", "p", "s"], ["xp", "Lam"])


@lru_cache(maxsize=64)
def _touchdown(spec, model) -> ca.Function:
    nq = model.nq
    xm, pm, sm = ca.MX.sym("x", 2 * nq), ca.MX.sym("p", len(model.names)), ca.MX.sym("s")
    pre = model.mech(xm, pm, sm)
    xf = _flatten(spec, model)(xm, pm, sm)
    xp, lam = _impact(spec, model)(xf, pm, sm)
    post = model.mech(xp, pm, sm)
    tv = ca.vertcat(pre[4], pre[5], post[4], post[5])
    return ca.Function("touchdown", [xm, pm, sm], [xf, xp, lam, tv], ["x", "p", "s"], ["xf", "xp", "Lam", "tv"])
