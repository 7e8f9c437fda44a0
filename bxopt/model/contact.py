"""Body-shackle contact: gap, the sliding constraints, friction, the compliant patch.

The shackle surface is the line through the pivot O at slope theta(t) (the toe sits
on it at distance D), taken as unbounded; the bird lies on its +n side,
n = (-sin theta, cos theta), e_t = (cos theta, sin theta).

* gap (signed support distance, m): g = n . J5 - sqrt(a^2 sin^2(phi_e - theta)
  + b^2 cos^2(phi_e - theta)), the height of the ellipse's lowest point.
* rigid model, sliding mode (assumption 2, (2-14), (2-15)): n . J5 - b = 0 and
  phi_e - theta = 0; the multipliers are the normal force N (N) and the patch moment
  M_c (N m) on the body. Coulomb friction -mu N s(v) e_t acts at the patch centre
  P_c = J5 - b n against its slip velocity v relative to the (turning) surface, with
  s(v) = tanh(v / eps_v) a regularized sign (stated: stick is approximated by a stiff
  viscous law of slope mu N / eps_v).
* compliant model (soft tissue): the penetration d = max(-g, 0) of the ellipse's
  lowest point gives a normal force N = k_n d - c_n d' that never pulls (rounded over
  w_c, exactly zero when apart), acting like the rigid model's at the patch centre,
  with the same regularized Coulomb friction; the flattened patch
  (length 2a under the body, assumption 2) gives a restoring moment towards the
  surface's orientation, a spring-damper M0 = -(k_rot (phi_e - theta) + c_rot
  (phi_e' - theta')) saturated at the patch's capacity: M = N a tanh(M0 / (N a)), since
  a non-negative pressure over the patch cannot have a moment above N a. It is a
  penalty form of the rigid model's sliding constraints gap = 0, phi_e = theta, and
  resolves impact and flattening in time. Measured (studies/contact_cases): with the
  damping grown like the stiffness (c ~ k, an overdamped, plastic limit) the end state
  approaches the rigid one (0.09 mm at 1000x the default stiffness, mu = 0), but the
  relaxation times c/k stay fixed, so the body creeps flat over tens of ms and the path
  differs by ~1-2 mm at most; with c ~ sqrt(k) a restitution remains and the patch
  bounces.
"""

from __future__ import annotations

import casadi as ca

#: Contact models by name (scenario key ``contact``).
CONTACT_MODELS = ("none", "rigid", "compliant")



def frame(theta):
    """(e_t, n): unit vectors along and normal to the shackle surface."""
    return ca.vertcat(ca.cos(theta), ca.sin(theta)), ca.vertcat(-ca.sin(theta), ca.cos(theta))


def rot(a):
    """2-D rotation matrix by angle a."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def gap(J5, phie, theta, a, b):
    """Signed distance of the ellipse's lowest point above the surface, m."""
    _, n = frame(theta)
    d = phie - theta
    return ca.dot(n, J5) - ca.sqrt(a ** 2 * ca.sin(d) ** 2 + b ** 2 * ca.cos(d) ** 2)


def surface_velocity(P, dtheta):
    """Velocity of the surface's material point at P (the surface turns about O), m/s."""
    return dtheta * ca.vertcat(-P[1], P[0])


def slide_constraints(J5, phie, theta, b):
    """The two flattened-body constraints (2-14), (2-15)."""
    _, n = frame(theta)
    return ca.vertcat(ca.dot(n, J5) - b, phie - theta)


def ramp(x, w):
    """max(x, 0) rounded over [0, w] (continuously differentiable, exactly 0 for x <= 0)."""
    return ca.if_else(x <= 0, 0, ca.if_else(x < w, x ** 2 / (2 * w), x - w / 2))
