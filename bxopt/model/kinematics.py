"""Planar (XY) kinematics of the thesis's bird model, Table 2-1 and eqs (2-1)-(2-16).

::

            J5 (body centre, ellipse a x b)
           /
      L4  /  (rigid with the body: phi_e = psi4 - phi5)
         J4 (hip)
          \\ L3 thigh
           J3 (knee)
          / L2 leg
        J2 (hock)
          \\ L1 foot
           J1 (toe, pinned to the shackle at distance D from the pivot O)
    O ---- shackle line at slope theta(t) ----

Generalized coordinates (2-1): q = [J1x, J1y, J5x, J5y, phi1, phi2, phi3, phi_e, phi4].
Absolute link angles: psi1 = theta + phi1, psi2 = psi1 - phi2, psi3 = psi2 + phi3,
psi4 = psi3 - phi4; J2 = J1 + L1 u(psi1), J3 = J2 - L2 u(psi2), J4 = J3 + L3 u(psi3),
J5 = J4 - L4 u(psi4), u(a) = (cos a, sin a). All functions work on CasADi symbols or numbers.
"""

from __future__ import annotations

import casadi as ca

#: Names of the generalized coordinates, in order (SI: m and rad).
Q_NAMES = ("J1x", "J1y", "J5x", "J5y", "phi1", "phi2", "phi3", "phi_e", "phi4")
#: Indices of the joint angles phi1..phi4 in q.
PHI_IDX = (4, 5, 6, 8)
PHIE_IDX = 7


def u(a):
    """Unit vector (cos a, sin a)."""
    return ca.vertcat(ca.cos(a), ca.sin(a))


def link_angles(theta, phi):
    """Absolute angles psi1..psi4 of foot, leg, thigh and L4 from theta and phi1..phi4."""
    p1 = theta + phi[0]
    p2 = p1 - phi[1]
    p3 = p2 + phi[2]
    p4 = p3 - phi[3]
    return p1, p2, p3, p4


def joints(J1, theta, phi, L):
    """Joint positions [J1, J2, J3, J4, J5] by forward kinematics (2-3), m."""
    p = link_angles(theta, phi)
    J2 = J1 + L[0] * u(p[0])
    J3 = J2 - L[1] * u(p[1])
    J4 = J3 + L[2] * u(p[2])
    J5 = J4 - L[3] * u(p[3])
    return [J1, J2, J3, J4, J5]


def body_orientation(theta, phi, phi5):
    """phi_e from (2-16b): theta + phi1 - phi2 + phi3 - phi4 - phi5, rad."""
    return link_angles(theta, phi)[3] - phi5


def toe_position(D, theta):
    """J1 = D u(theta) (2-2), m."""
    return D * u(theta)


def q_phi(q):
    """The joint angles phi1..phi4 from q."""
    return [q[i] for i in PHI_IDX]
