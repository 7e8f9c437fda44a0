"""Resting start postures: the bird in static equilibrium on the pallet at a phase's start.

``initial = "rest"`` in a phase asks for the joint angles at which the bird, at rest on
the pallet held at its start angle, is in static equilibrium under the joint springs,
gravity, the shackle (the pinned toe) and, where the body lies on the surface, the
rigid contact. Two steps, both on the model's own Functions:

1. the stable equilibrium nearest the joints' rest angles: a local minimum of the
   potential V(phi) (gravity and springs, ``Model.mech`` on the reduced coordinates'
   configuration q(phi), ``bxopt.model.joint_ode``) from the rest angles, by IPOPT; with rigid
   contact subject to gap >= 0, and, where that binds, on the flattened body's
   constraints ("slide": the body lies on the surface; its normal force must press,
   N >= 0);
2. the root of the mode's reduced equations of motion at zero joint rates, phidd(phi) =
   0, by CasADi's Newton rootfinder from that minimum (|phidd| < 1e-12 rad/s^2). In the
   slide mode they include the contact constraints through their Baumgarte-stabilized
   acceleration equations (alpha^2 C = 0 at rest), so the root lies on the surface.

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
#: Steps of the continuation in gravity.
GRAVITY_STEPS = 10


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
    """(IPOPT minimizer of V, rootfinder of phidd = 0, phidd Function, n) of a mode."""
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
    rf = ca.rootfinder("rest", "newton", g, {"abstol": REST_ABSTOL, "max_iter": 60, "error_on_fail": True})
    x = red.full(xr, p, 0.0)[0]
    _, _, C, _, _, V, gap = m.mech(x, p, 0.0)
    cons = C[5:] if spec.mode != "free" else gap
    nlp = ca.nlpsol("rest_min", "ipopt", {"x": phi, "p": p, "f": V, "g": cons},
                    {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                     "ipopt.max_iter": 500})
    return nlp, rf, g, n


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

    _, _, g, n = _solvers(spec)
    red = build_reduced(spec)
    xr = np.concatenate([phi, np.zeros(n + 2)])
    res = float(np.max(np.abs(np.asarray(g(phi, p)))))
    ch = red.model.channel_names
    y = np.asarray(red.chan(xr, p, 0.0)).ravel()
    return res, float(y[ch.index("gap")]), float(y[ch.index("N")])


def _solve(spec: ModelSpec, p: np.ndarray, guess: np.ndarray, bounded: bool) -> np.ndarray:
    """Minimize V from the guess (gap >= 0 when ``bounded``, the mode's contact
    constraints in slide), then polish the root of phidd = 0 (raises RuntimeError)."""
    nlp, rf, _, _ = _solvers(spec)
    kw = {}
    if spec.mode == "free":
        kw = {"lbg": 0.0 if bounded else -np.inf, "ubg": np.inf}
    else:
        kw = {"lbg": 0.0, "ubg": 0.0}
    r = nlp(x0=guess, p=p, **kw)
    if not nlp.stats()["success"]:
        raise RuntimeError(nlp.stats()["return_status"])
    return np.asarray(rf(np.asarray(r["x"]).ravel(), p)).ravel()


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
        phs = _solve(specs["slide"], p, phi, bounded=True)
    except RuntimeError as e:
        raise InputError(where, f"no resting posture found (body on the surface: {e}); give phi_deg instead") from None
    res, gap, N = _state(specs["slide"], p, phs)
    if N < 0:
        raise InputError(where, f"no resting posture found: lying on the surface the body would pull on it "
                                f"(N = {N:.3g} N); give phi_deg instead")
    return Posture(tuple(phs), "slide", res, gap, N)
