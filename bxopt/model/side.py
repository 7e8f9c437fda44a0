"""Energies -> constrained Lagrange DAE by automatic differentiation (CasADi SX).

Equations (3-1): d/dt dT/dqd - dT/dq + dV/dq + dDr/dqd = Q + G^T lam, with the
constraints C(q, t) = 0 of the active mode and G = dC/dq. Nothing of Tables 3-1 to
3-4 is typed in: M, the velocity-product terms, dV/dq, G and the constraint
derivatives all come from CasADi's AD of T, V, Dr and C.

Index reduction (stated): index 1 with Baumgarte stabilization. The algebraic
unknowns are z = [qdd, lam]; the algebraic equations are

    M qdd - G^T lam - rhs(q, qd, t) = 0
    Cdd + 2 alpha Cd + alpha^2 C = 0          (Cd, Cdd by AD, rheonomic terms included)

which is index 1 because [[M, -G^T], [G, 0]] is regular (M is singular in phi4 alone,
and phi4 moves phi_e through the constraints, where I4 > 0).

Constraint form (stated): the toe constraint is Cartesian, J1 - D u(theta(t)) = 0,
not the thesis's |J1|^2 = D^2, arg J1 = theta (2-13), so that lam[0:2] is the shackle's
force on the toe in N directly. The hip cut J5 - J5(J1, phi, theta) = 0 gives lam[2:4],
the force on the body through the hip (thesis F_c5 up to sign), and (2-16b) gives
lam[4], the moment on the body through the hip.

Time is normalized: the integrator runs s in [0, 1], physical t = T s with the phase
duration T a parameter, so a phase's duration can be a decision variable later.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from . import contact as ct
from . import kinematics as kin
from .channels import CHANNELS
from .lagrange import Model, Sym, Terms, assemble, ddt_factory, init_from_angles
from .laws import FINGER_PULSES, JOINT_LAWS, motion_param_names, shackle_angle, table

__all__ = ["CHANNELS", "Model", "ModelSpec", "build_model", "param_names"]

NQ = 9


@dataclass(frozen=True)
class ModelSpec:
    """Build-time (structural) choices; everything numeric is a parameter p.

    joint_law: name in ``bxopt.model.laws.JOINT_LAWS``.
    finger: "half-sine", "raised-cosine" or "table" ("none" is a half-sine of zero peak).
    n_table: number of table points when finger == "table".
    mode: a key of ``MODES``: "free" (no body contact), "slide" (rigid contact, the body
        flattened and sliding) or "compliant" (the soft-tissue contact force).
    shackle_law: name in ``bxopt.model.laws.SHACKLE_LAWS``: "constant-rate" (theta0 + omega t) or a
        finite-acceleration motion law of ``bxopt.model.laws.MOTION_LAWS``.
    n_motion: number of the motion law's shape coefficients (the servo's).
    plane: "XY" (F-1, SF-2b: this module) or "XZ" (SF-2a, the plan view: ``bxopt.model.plan_view``).
    """

    joint_law: str = "linear"
    finger: str = "half-sine"
    n_table: int = 0
    mode: str = "free"
    shackle_law: str = "constant-rate"
    plane: str = "XY"
    n_motion: int = 0


def param_names(spec: ModelSpec) -> tuple[str, ...]:
    """Names of the entries of the parameter vector p, in order."""
    if spec.plane == "XZ":
        from .plan_view import plan_param_names

        return plan_param_names(spec)
    names = ["T", "t_off", "D", "theta0", "omega", "g", "alpha", "R", "yaw"]
    names += [f"m{i}" for i in range(1, 5)] + [f"L{i}" for i in range(1, 5)]
    names += ["phi5", "a", "b"] + [f"I{i}" for i in range(1, 5)]
    names += [f"k{i}" for i in range(1, 5)] + [f"c{i}" for i in range(1, 5)]
    names += [f"rest{i}" for i in range(1, 5)] + ["blend"]
    names += ["mu", "eps_v", "k_n", "c_n", "k_rot", "c_rot", "cap_moment", "w_c"]
    names += ["F_dir", "F_dX", "F_dY"]
    names += list(motion_param_names(spec.shackle_law, spec.n_motion))
    if spec.finger == "table":
        names += [f"F_t{j}" for j in range(spec.n_table)] + [f"F_v{j}" for j in range(spec.n_table)]
    else:
        names += ["F_peak", "F_start", "F_dur"]
    return tuple(names)


#: Channels that are in-plane coordinates: (x, y) in the XY phases, (x, z) in SF-2a.
PLANE_NOTE = "J*x, J*y are in-plane coordinates: (X, Y) in F-1/SF-2b, (X, Z) in SF-2a; J*X, J*Y, J*Z are global"


def _constraints_free(q, th, P):
    """Free chain (no body contact): toe pinned, hip cut, orientation (2-13, 2-16a,b)."""
    J1 = q[0:2]
    phi = kin.q_phi(q)
    L = [P.L1, P.L2, P.L3, P.L4]
    J5k = kin.joints(J1, th, phi, L)[4]
    return ca.vertcat(J1 - kin.toe_position(P.D, th), q[2:4] - J5k,
                      q[kin.PHIE_IDX] - kin.body_orientation(th, phi, P.phi5))


def _constraints_slide(q, th, P):
    """Body flattened on the shackle and sliding: free chain + (2-14), (2-15)."""
    return ca.vertcat(_constraints_free(q, th, P), ct.slide_constraints(q[2:4], q[kin.PHIE_IDX], th, P.b))


#: Modes: name -> (constraint builder, number of constraints). "free" and "compliant"
#: share the free chain's constraints (the compliant contact is an applied force).
MODES = {"free": (_constraints_free, 5), "slide": (_constraints_slide, 7), "compliant": (_constraints_free, 5)}


def to_global(x, y, yaw, R):
    """Global (X, Y, Z) of a point (x, y) in the pallet's vertical plane after the pallet
    has turned by ``yaw`` about the vertical axis at distance R behind the pivot."""
    return (-R + (R + x) * ca.cos(yaw), y, (R + x) * ca.sin(yaw))


def q_of_angles(P: Sym, th, ang):
    """q on the free chain's constraint set (toe pinned, hip cut, orientation 2-16b) from
    the four joint angles ``ang`` at shackle slope ``th`` (rad): the one map from joint
    angles to coordinates (the initial state's, and the joint-angle ODE's)."""
    ang = [ang[i] for i in range(4)]
    q = ca.SX.zeros(NQ)
    J1 = kin.toe_position(P.D, th)
    q[0:2] = J1
    q[2:4] = kin.joints(J1, th, ang, [P.L1, P.L2, P.L3, P.L4])[4]
    for j, i in enumerate(kin.PHI_IDX):
        q[i] = ang[j]
    q[kin.PHIE_IDX] = kin.body_orientation(th, ang, P.phi5)
    return q


@lru_cache(maxsize=32)
def build_model(spec: ModelSpec = ModelSpec()) -> Model:
    """Derive the DAE of ``spec`` by AD and wrap it in Functions (cached per spec)."""
    if spec.plane == "XZ":
        from .plan_view import build_plan_model

        return build_plan_model(spec)
    names = param_names(spec)
    P = Sym(names)
    q = ca.SX.sym("q", NQ)
    v = ca.SX.sym("v", NQ)
    s = ca.SX.sym("s")
    t = P.t_off + P.T * s                          # phase-local physical time, s
    th = shackle_angle(spec.shackle_law, spec.n_motion, t, P)
    L = [P.L1, P.L2, P.L3, P.L4]
    m = [P.m1, P.m2, P.m3, P.m4]
    I = [P.I1, P.I2, P.I3, P.I4]
    ddt = ddt_factory(q, v, s, P.T)

    # ---- positions of the mass points (2-5)-(2-8) and link angles
    J1 = q[0:2]
    phi = kin.q_phi(q)
    Jl = kin.joints(J1, th, phi, L)               # leg joints from (J1, phi, theta)
    psi = kin.link_angles(th, phi)
    Pm = [(Jl[0] + Jl[1]) / 2, (Jl[1] + Jl[2]) / 2, (Jl[2] + Jl[3]) / 2]
    J5 = q[2:4]
    phie = q[kin.PHIE_IDX]
    dth = ca.jacobian(th, s) / P.T
    et, en = ct.frame(th)

    # ---- energies (3-2a-c); the shackle's own energy is prescribed and left out
    Vm = [ddt(p) for p in Pm]
    Tk = sum(0.5 * m[i] * ca.dot(Vm[i], Vm[i]) + 0.5 * I[i] * ddt(psi[i]) ** 2 for i in range(3))
    Tk += 0.5 * m[3] * ca.dot(v[2:4], v[2:4]) + 0.5 * I[3] * v[kin.PHIE_IDX] ** 2
    law = JOINT_LAWS[spec.joint_law]
    k = [P.k1, P.k2, P.k3, P.k4]
    c = [P.c1, P.c2, P.c3, P.c4]
    rest = [P.rest1, P.rest2, P.rest3, P.rest4]
    Vs = sum(law(i, phi[i], k[i], rest[i], P.blend) for i in range(4))
    Vg = P.g * (sum(m[i] * Pm[i][1] for i in range(3)) + m[3] * J5[1])
    V = Vg + Vs
    dphi = [v[i] for i in kin.PHI_IDX]
    Dr = sum(0.5 * c[i] * dphi[i] ** 2 for i in range(4))

    # ---- finger load on the body centre (4-1)
    if spec.finger == "table":
        nt = spec.n_table
        Fmag = table(t, [P[f"F_t{j}"] for j in range(nt)], [P[f"F_v{j}"] for j in range(nt)])
    else:
        Fmag = FINGER_PULSES[spec.finger](t, P.F_peak, P.F_start, P.F_dur)
    Fx = Fmag * ca.cos(P.F_dir)
    Fy = Fmag * ca.sin(P.F_dir)
    Mf = Fx * P.F_dY - Fy * P.F_dX
    Q = ca.SX.zeros(NQ)
    Q[2], Q[3], Q[kin.PHIE_IDX] = Fx, Fy, Mf

    # ---- constraints of the mode
    cfun, nc = MODES[spec.mode]
    C = cfun(q, th, P)
    a = ca.SX.sym("a", NQ)
    lam = ca.SX.sym("lam", nc)

    # ---- contact (forces on the body; power from the moving surface; dissipation)
    # Both contact models act through the patch centre Pc = J5 - b n below the body
    # centre (the flattened body's contact point, assumption 2): a normal force N, a
    # friction force Ff along e_t against the slip velocity of Pc relative to the
    # turning surface, and a patch moment Mc. The generalized force of a force F at Pc
    # is F on the J5 rows (Pc moves with J5 and with the surface's normal only).
    gap = ct.gap(J5, phie, th, P.a, P.b)
    Pc = J5 - P.b * en
    v_slide = ca.dot(et, ddt(Pc) - ct.surface_velocity(Pc, dth))
    Qc = ca.SX.zeros(NQ)                                         # applied contact forces
    zero = ca.SX(0)
    if spec.mode == "slide":
        Nn, Mc = lam[5], lam[6]
        Ff = -P.mu * Nn * ca.tanh(v_slide / P.eps_v)
        Qc[2], Qc[3] = Ff * et[0], Ff * et[1]
        Gc = ca.jacobian(C[5:7], q)
        P_c_diss = -Ff * v_slide
        P_c_in = ca.dot(ca.mtimes(Gc.T, lam[5:7]), v) + ca.dot(Qc, v) + P_c_diss
        contact_flag = ca.SX(1)
    elif spec.mode == "compliant":
        dphie = v[kin.PHIE_IDX]
        pen = ct.ramp(-gap, P.w_c)                               # penetration, m (C1, 0 when apart)
        Nn = ct.ramp(P.k_n * pen - P.c_n * ct.ramp(pen, P.w_c) / (pen + P.w_c) * ddt(gap), 1e-3)
        Ff = -P.mu * Nn * ca.tanh(v_slide / P.eps_v)
        M0 = -(P.k_rot * (phie - th) + P.c_rot * (dphie - dth))
        cap = Nn * P.a + 1e-9                                    # the patch's moment capacity
        Mc = ca.if_else(P.cap_moment > 0.5, cap * ca.tanh(M0 / cap), Nn / (Nn + 1e-3) * M0)
        F = Nn * en + Ff * et
        Qc[2], Qc[3], Qc[kin.PHIE_IDX] = F[0], F[1], Mc
        P_c_diss = -(ca.dot(F, ddt(Pc) - ct.surface_velocity(Pc, dth)) + Mc * (dphie - dth))
        P_c_in = ca.dot(Qc, v) + P_c_diss
        contact_flag = ca.if_else(gap < 0, 1, 0)
    else:
        Nn = Ff = Mc = P_c_in = P_c_diss = zero
        contact_flag = ca.SX(0)

    # ---- power: input = finger + shackle force at the moving toe + toe spring-damper
    #      torque times the shackle rate (that joint is fixed to the shackle) + the
    #      contact's work from the moving surface; dissipation = dampers + contact losses
    Ftoe = lam[0:2]
    tau_toe = -ca.gradient(law(0, phi[0], k[0], rest[0], P.blend), q)[kin.PHI_IDX[0]] - c[0] * dphi[0]
    P_in = ca.dot(Q, v) + ca.dot(Ftoe, v[0:2]) + tau_toe * dth + P_c_in
    P_diss = 2 * Dr + P_c_diss

    # ---- consistent initial state from joint angles and rates at s = 0 (free chain)
    th0 = ca.substitute(th, s, 0)

    def q0_of(ang):
        return q_of_angles(P, th0, ang)

    init = init_from_angles(q, v, s, P, q0_of, ddt(_constraints_free(q, th, P)), list(kin.PHI_IDX),
                            [0, 1, 2, 3, kin.PHIE_IDX], 4)

    # ---- output channels
    G = ca.jacobian(C, q)
    Gf = ca.jacobian(C[0:5], q)
    Qcon = ca.mtimes(Gf.T, lam[0:5])              # generalized forces of the chain's constraints
    mom = sum(m[i] * Vm[i] for i in range(3)) + m[3] * v[2:4]
    dmom = ca.jtimes(mom, q, v) + ca.jtimes(mom, v, a) + ca.jacobian(mom, s) / P.T
    mtot = m[0] + m[1] + m[2] + m[3]
    F_contact = Nn * en + Ff * et if spec.mode != "free" else ca.SX.zeros(2)
    mom_res = dmom - ca.vertcat(0, -mtot * P.g) - ca.vertcat(Fx, Fy) - Ftoe - F_contact
    Jall = kin.joints(J1, th, phi, L)
    vals = {
        "theta": th,
        **{f"J{i + 1}{cc}": Jall[i][j] for i in range(5) for j, cc in enumerate("xy")},
        "phi1": phi[0], "phi2": phi[1], "phi3": phi[2], "phi4": phi[3], "phi_e": phie,
        "dphi1": dphi[0], "dphi2": dphi[1], "dphi3": dphi[2], "dphi4": dphi[3],
        "dphi_e": v[kin.PHIE_IDX],
        "V5x": v[2], "V5y": v[3],
        "F_toe_x": Ftoe[0], "F_toe_y": Ftoe[1],
        "F_toe_t": ca.dot(Ftoe, et), "F_toe_n": ca.dot(Ftoe, en),
        "F_body_x": Qcon[2], "F_body_y": Qcon[3], "M_body": Qcon[kin.PHIE_IDX],
        "tau1": Qcon[4], "tau2": Qcon[5], "tau3": Qcon[6], "tau4": Qcon[8],
        "F_finger_x": Fx, "F_finger_y": Fy, "M_finger": Mf,
        "T": Tk, "V": V, "P_in": P_in, "P_diss": P_diss,
        "px": mom[0], "py": mom[1], "mom_res_x": mom_res[0], "mom_res_y": mom_res[1],
        "gap": gap, "N": Nn, "F_fric": Ff, "M_c": Mc, "v_slide": v_slide, "P_fric": P_c_diss,
        "contact": contact_flag,
    }
    for i in range(5):
        X, Y, Z = to_global(Jall[i][0], Jall[i][1], P.yaw, P.R)
        vals[f"J{i + 1}X"], vals[f"J{i + 1}Y"], vals[f"J{i + 1}Z"] = X, Y, Z
    if spec.mode == "free":
        indicators, events, ni, mi = [gap], (("touchdown", "slide"),), None, None
    elif spec.mode == "slide":
        indicators, events, ni, mi = [lam[5]], (("release", "free"),), 5, 6
    else:
        indicators, events, ni, mi = [], (), None, None
    del G
    tm = Terms(q=q, v=v, s=s, P=P, T=Tk, V=V, Dr=Dr, Q=Q + Qc, C=C, lam=lam, a=a, P_in=P_in, P_diss=P_diss,
               init=init, channels=vals, gap=gap, indicators=indicators, events=events,
               normal_index=ni, moment_index=mi)
    return assemble(spec, tm)
