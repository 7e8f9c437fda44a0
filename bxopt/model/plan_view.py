"""SF-2a: the pallet's swing about a vertical axis, in the plan view (XZ), Table 2-1.

::

        Z (lateral)
        ^         left wall  (offset w_l from the pallet centreline)
        |   ______________________________
        |  |      body (a x c)            |
        |  |  J5 ==== L_b ==== J4 ---- leg (L_t) ---- J1 (toe, on the pallet at D cos theta_p)
    A --+--O------------------------------+------------> pallet centreline, turned by theta_y
     axis  pivot (R from the axis)  right wall (offset w_r)

Coordinates (Table 2-1, XZ column): q = [J1x, J1z, J5x, J5z, beta1, beta_e, beta4]; the
pallet turns by theta_y(t) = theta_y0 + omega_y t about the vertical axis A = (-R, 0),
the pivot O is at R from it and the toe at R + D cos theta_p (the notes: the toe speed of
Table 4-2 is omega_y (R + D cos theta_p)). The leg is one straight line in plan, of
projected length L_t, at angle theta_y + beta1 (J2, J3 are not coordinates here:
assumption 6); the hip-to-centre link has projected length L_b and angle beta_e, with
beta_e = theta_y + beta1 - beta4 (2-16b). 2 DOF.

Masses: foot, leg, thigh at the midpoints of their projected segments (lengths in the
ratio L1 : L2 : L3 summing to L_t), rods about the vertical axis; the body m4 at J5 with
the plan-view ellipsoid inertia m4 (a^2 + c^2) / 5.

Gravity (stated choice, flag g_incline): on the pallet inclined at theta_p, each mass
feels m g sin(theta_p) down the slope, i.e. towards the pivot, -u(theta_y) in plan. The
thesis's Table 3-3 puts m4 g sqrt(3)/3 = m4 g tan(30 deg) along X, which is the
horizontal force that would hold a mass on a frictionless 30 deg incline, not the
driving component along it (erratum 9). Treated as an applied force (its power is in
P_in), since its direction turns with the pallet.

Sidewalls (§4.6.2): two walls parallel to the centreline at lateral offsets +w_l (left)
and -w_r (right), turning with the pallet. The body's plan ellipse touches a wall when
its support distance reaches the wall: rigid contact then adds the unilateral
constraint gap = 0 (plastic impact at touch-down, sliding with Coulomb friction at the
support point, release when the normal force would pull), through the same event
engine as the shackle contact.
"""

from __future__ import annotations

import casadi as ca

from . import contact as ct
from .lagrange import Model, Sym, Terms, assemble, ddt_factory, init_from_angles
from .laws import motion_param_names, shackle_angle, shackle_rate

NQ = 7
IDX_B1, IDX_BE, IDX_B4 = 4, 5, 6

#: Modes of the plan view: free, or sliding along one wall.
PLAN_MODES = ("free", "wall_left", "wall_right")


def plan_param_names(spec) -> tuple[str, ...]:
    """Names of the entries of p for the plan-view model."""
    names = ["T", "t_off", "D", "theta_p", "R", "theta0", "omega", "g", "g_incline", "alpha"]
    names += ["m1", "m2", "m3", "m4", "L1", "L2", "L3", "L_t", "L_b", "I4p", "a", "b", "c"]
    names += ["k1", "k4", "c1", "c4", "rest1", "rest4", "w_l", "w_r", "mu", "eps_v"]
    names += list(motion_param_names(spec.shackle_law, spec.n_motion))
    return tuple(names)


def _u(a):
    return ca.vertcat(ca.cos(a), ca.sin(a))


def _perp(a):
    return ca.vertcat(-ca.sin(a), ca.cos(a))


def plan_q_of_angles(P: Sym, thy, b1, b4):
    """q on the plan view's free constraint set from the hip and toe angles beta1, beta4 at
    the pallet's turn ``thy`` (rad): the one map from its joint angles to coordinates (the
    initial state's, and the joint-angle ODE's)."""
    q = ca.SX.zeros(NQ)
    J1 = ca.vertcat(-P.R, 0) + (P.R + P.D * ca.cos(P.theta_p)) * _u(thy)
    be = thy + b1 - b4
    J4 = J1 - P.L_t * _u(thy + b1)
    q[0:2] = J1
    q[2:4] = J4 - P.L_b * _u(be)
    q[IDX_B1], q[IDX_BE], q[IDX_B4] = b1, be, b4
    return q


def build_plan_model(spec) -> Model:
    """The SF-2a DAE of ``spec.mode`` by AD (see the module docstring)."""

    P = Sym(plan_param_names(spec))
    q = ca.SX.sym("q", NQ)
    v = ca.SX.sym("v", NQ)
    s = ca.SX.sym("s")
    t = P.t_off + P.T * s
    thy = shackle_angle(spec.shackle_law, spec.n_motion, t, P)
    ddt = ddt_factory(q, v, s, P.T)
    dthy = shackle_rate(spec.shackle_law, spec.n_motion, t, s, P)

    A = ca.vertcat(-P.R, 0)
    O = A + P.R * _u(thy)                          # the pallet's pivot
    Dp = P.D * ca.cos(P.theta_p)
    J1, J5 = q[0:2], q[2:4]
    b1, be, b4 = q[IDX_B1], q[IDX_BE], q[IDX_B4]
    d = _u(thy + b1)                               # leg direction (hip -> toe)
    Ls = P.L1 + P.L2 + P.L3
    Lp = [P.L_t * P.L1 / Ls, P.L_t * P.L2 / Ls, P.L_t * P.L3 / Ls]
    J2 = J1 - Lp[0] * d
    J3 = J2 - Lp[1] * d
    J4 = J3 - Lp[2] * d
    Pm = [(J1 + J2) / 2, (J2 + J3) / 2, (J3 + J4) / 2]
    m = [P.m1, P.m2, P.m3, P.m4]

    # ---- energies
    Vm = [ddt(p) for p in Pm]
    w_leg = dthy + v[IDX_B1]
    Tk = sum(0.5 * m[i] * ca.dot(Vm[i], Vm[i]) + 0.5 * (m[i] * Lp[i] ** 2 / 12) * w_leg ** 2 for i in range(3))
    Tk += 0.5 * m[3] * ca.dot(v[2:4], v[2:4]) + 0.5 * P.I4p * v[IDX_BE] ** 2
    V = 0.5 * P.k1 * (b1 - P.rest1) ** 2 + 0.5 * P.k4 * (b4 - P.rest4) ** 2
    Dr = 0.5 * P.c1 * v[IDX_B1] ** 2 + 0.5 * P.c4 * v[IDX_B4] ** 2

    # gravity along the incline, towards the pivot (applied force)
    gdir = -_u(thy)
    Q = ca.SX.zeros(NQ)
    F_grav = [P.g_incline * m[i] * P.g * ca.sin(P.theta_p) * gdir for i in range(4)]
    for i in range(3):
        Q += ca.mtimes(ca.jacobian(Pm[i], q).T, F_grav[i])
    Q[2:4] += F_grav[3]

    # ---- constraints: toe on the turning pallet, hip cut, orientation (2-13, 2-16a,b)
    C_free = ca.vertcat(J1 - (A + (P.R + Dp) * _u(thy)),
                        J5 - (J4 - P.L_b * _u(be)),
                        be - (thy + b1 - b4))
    # ---- sidewalls: gaps of the plan ellipse to each wall
    side = _perp(thy)
    lat = ca.dot(side, J5 - O)
    dd = be - thy
    h = ca.sqrt(P.a ** 2 * ca.sin(dd) ** 2 + P.c ** 2 * ca.cos(dd) ** 2)
    g_left = P.w_l - lat - h
    g_right = P.w_r + lat - h
    mode = spec.mode
    if mode == "wall_left":
        C = ca.vertcat(C_free, g_left)
    elif mode == "wall_right":
        C = ca.vertcat(C_free, g_right)
    elif mode == "free":
        C = C_free
    else:
        raise ValueError(f"SF-2a has modes {PLAN_MODES}, not {mode!r}")
    nc = C.shape[0]
    lam = ca.SX.sym("lam", nc)
    a = ca.SX.sym("a", NQ)

    # ---- wall contact: normal force (the multiplier), friction at the support point
    zero = ca.SX(0)
    Nn = Ff = P_c_in = P_c_diss = zero
    v_slide = zero
    Qc = ca.SX.zeros(NQ)
    contact_flag = ca.SX(0)
    if mode in ("wall_left", "wall_right"):
        nrm = side if mode == "wall_left" else -side         # outward, towards the wall
        R = ct.rot(be)
        nb = ca.mtimes(R.T, nrm)
        hs = ca.sqrt(P.a ** 2 * nb[0] ** 2 + P.c ** 2 * nb[1] ** 2)
        Ps = J5 + ca.mtimes(R, ca.vertcat(P.a ** 2 * nb[0], P.c ** 2 * nb[1]) / hs)
        vmat = v[2:4] + v[IDX_BE] * ca.vertcat(-(Ps[1] - J5[1]), Ps[0] - J5[0])
        vwall = dthy * ca.vertcat(-(Ps[1] - A[1]), Ps[0] - A[0])
        et = _u(thy)
        v_slide = ca.dot(et, vmat - vwall)
        Nn = lam[5]
        Ff = -P.mu * Nn * ca.tanh(v_slide / P.eps_v)
        F = Ff * et
        r = Ps - J5
        Qc[2], Qc[3] = F[0], F[1]
        Qc[IDX_BE] = r[0] * F[1] - r[1] * F[0]
        Gc = ca.jacobian(C[5:6], q)
        P_c_diss = -Ff * v_slide
        P_c_in = ca.dot(ca.mtimes(Gc.T, lam[5:6]), v) + ca.dot(Qc, v) + P_c_diss
        contact_flag = ca.SX(1)

    # ---- power: toe force at the moving toe, toe spring-damper torque times the pallet
    #      rate, gravity (applied), wall contact input; dissipation: dampers, friction
    Ftoe = lam[0:2]
    tau_toe = -P.k1 * (b1 - P.rest1) - P.c1 * v[IDX_B1]
    P_grav = sum(ca.dot(F_grav[i], Vm[i]) for i in range(3)) + ca.dot(F_grav[3], v[2:4])
    P_in = ca.dot(Ftoe, v[0:2]) + tau_toe * dthy + P_grav + P_c_in
    P_diss = 2 * Dr + P_c_diss

    # ---- initial state from (beta1, beta4) and their rates (entries 0 and 3 of phi)
    thy0 = ca.substitute(thy, s, 0)

    def q0_of(ang):
        return plan_q_of_angles(P, thy0, ang[0], ang[3])

    init = init_from_angles(q, v, s, P, q0_of, ddt(C_free), [IDX_B1, 5, 5, IDX_B4], [0, 1, 2, 3, IDX_BE], 4)

    # ---- channels (in-plane x, y hold X, Z here)
    G = ca.jacobian(C, q)
    Gf = ca.jacobian(C[0:5], q)
    Qcon = ca.mtimes(Gf.T, lam[0:5])
    mom = sum(m[i] * Vm[i] for i in range(3)) + m[3] * v[2:4]
    dmom = ca.jtimes(mom, q, v) + ca.jtimes(mom, v, a) + ca.jacobian(mom, s) / P.T
    F_wall = zero * side
    if mode in ("wall_left", "wall_right"):
        F_wall = -(side if mode == "wall_left" else -side) * Nn + Ff * _u(thy)
    mom_res = dmom - sum(F_grav[i] for i in range(4)) - Ftoe - F_wall
    et, en = _u(thy), side
    Js = [J1, J2, J3, J4, J5]
    # global heights on the incline: Y = (distance from the pivot along the pallet) tan(theta_p);
    # the body centre sits b above the surface, b / cos(theta_p) higher
    heights = [ca.dot(et, Jj - O) * ca.tan(P.theta_p) for Jj in Js]
    heights[4] = heights[4] + P.b / ca.cos(P.theta_p)
    vals = {
        "theta": thy,
        **{f"J{i + 1}{cc}": Js[i][j] for i in range(5) for j, cc in enumerate("xy")},
        "phi1": b1, "phi2": zero, "phi3": zero, "phi4": b4, "phi_e": be,
        "dphi1": v[IDX_B1], "dphi2": zero, "dphi3": zero, "dphi4": v[IDX_B4], "dphi_e": v[IDX_BE],
        "V5x": v[2], "V5y": v[3],
        "F_toe_x": Ftoe[0], "F_toe_y": Ftoe[1],
        "F_toe_t": ca.dot(Ftoe, et), "F_toe_n": ca.dot(Ftoe, en),
        "F_body_x": Qcon[2], "F_body_y": Qcon[3], "M_body": Qcon[IDX_BE],
        "tau1": Qcon[IDX_B1], "tau2": zero, "tau3": zero, "tau4": Qcon[IDX_B4],
        "F_finger_x": zero, "F_finger_y": zero, "M_finger": zero,
        "T": Tk, "V": V, "P_in": P_in, "P_diss": P_diss,
        "px": mom[0], "py": mom[1], "mom_res_x": mom_res[0], "mom_res_y": mom_res[1],
        "gap": ca.fmin(g_left, g_right), "N": Nn, "F_fric": Ff, "M_c": zero, "v_slide": v_slide,
        "P_fric": P_c_diss, "contact": contact_flag,
    }
    for i in range(5):
        vals[f"J{i + 1}X"], vals[f"J{i + 1}Y"], vals[f"J{i + 1}Z"] = Js[i][0], heights[i], Js[i][1]
    if mode == "free":
        indicators, events, ni = [g_left, g_right], (("touchdown", "wall_left"), ("touchdown", "wall_right")), None
    else:
        indicators, events, ni = [lam[5]], (("release", "free"),), 5
    del G
    tm = Terms(q=q, v=v, s=s, P=P, T=Tk, V=V, Dr=Dr, Q=Q + Qc, C=C, lam=lam, a=a, P_in=P_in, P_diss=P_diss,
               init=init, channels=vals, gap=ca.fmin(g_left, g_right), indicators=indicators, events=events,
               normal_index=ni, moment_index=None)
    return assemble(spec, tm)
