"""Where a phase starts: the mappings from the previous phase's end (or its given or
resting state) to the new phase's start state, and the motion law's stop.

Each is the numerical use of a transition Function of ``bxopt.hybrid.transitions``
(corotation, plan_start, flatten, impact), with the models and parameter vectors of the
backend that runs the phase (``backend.model_and_params``), so the DAE and the compiled
backend start every phase by the same maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..params import MIN_PLAN_LEG, Phase
from .phases import kind_of, model_spec, phase_modes
from .rules import release_indicator, release_record
from .transitions import apply_flatten, apply_impact, corotate, plan_start_state

__all__ = ["J5_CHECK_TOL", "PHIE_CHECK_TOL", "Carry", "at_rest", "check_initial", "end_rate", "motion_stop",
           "start_state"]

#: Tolerances of the check of a given J5 / phi_e against the forward kinematics:
#: tables print J5 to 1 mm and angles to 0.01 deg, so 2 mm and 0.5 deg are generous.
J5_CHECK_TOL = 2e-3
PHIE_CHECK_TOL = math.radians(0.5)


def check_initial(phase: Phase, idx: int, x0: np.ndarray) -> None:
    ini = phase.initial
    if ini.J5 is not None:
        d = float(np.hypot(*(x0[2:4] - np.asarray(ini.J5))))
        if d > J5_CHECK_TOL:
            raise InputError(
                f"phase[{idx}].initial.J5",
                f"({ini.J5[0]:.4g}, {ini.J5[1]:.4g}) m is {d * 1e3:.1f} mm from the forward kinematics "
                f"of the given angles ({x0[2]:.4g}, {x0[3]:.4g}) m; allowed {J5_CHECK_TOL * 1e3:.0f} mm "
                "(drop J5 or correct phi)")
    if ini.phi_e is not None:
        d = abs(float(x0[7]) - ini.phi_e)
        if d > PHIE_CHECK_TOL:
            raise InputError(
                f"phase[{idx}].initial.phi_e",
                f"{math.degrees(ini.phi_e):.4g} deg disagrees with (2-16b) of the given angles "
                f"({math.degrees(float(x0[7])):.4g} deg) by more than "
                f"{math.degrees(PHIE_CHECK_TOL):.1f} deg (drop phi_e, or correct phi or bird.phi5)")


@dataclass
class Carry:
    """What passes from one phase to the next."""

    slope: float                      # shackle slope theta_p, rad
    yaw: float = 0.0                  # pallet turn about the vertical axis, rad
    x: np.ndarray | None = None       # end state of the previous phase
    mode: str | None = None
    plane: str = "XY"
    x_side: np.ndarray | None = None  # last XY (side-plane) state and its mode
    mode_side: str | None = None
    plan_lengths: tuple[float, float] | None = None   # (L_t, L_b) projected at the XY end
    omega: float = 0.0                # the previous phase's pallet rate, rad/s


def start_state(scenario, phase, idx, carry: Carry, T, events, t_start, backend):
    """(model, mode, x0, theta0, plan lengths) at the start of a phase.

    Mappings (stated): XY -> XY keeps the positions; XY -> SF-2a projects the side-plane
    chain on the horizontal (L_t = J1x - J4x, L_b = J4x - J5x, beta = 0) and keeps the
    horizontal velocities; SF-2a -> XY restarts from the last side-plane configuration
    (SF-2a does not move the hock and knee: assumption 6) at rest relative to the
    pallet, and the plan-view swing it ends with is dropped (reported). Every start
    that continues a run then maps the velocities by a plastic impact onto the new
    phase's constraints (a pallet starting to turn jerks the toe).
    """
    modes = phase_modes(phase)
    xz = kind_of(phase).plane == "XZ"
    theta0 = carry.yaw if xz else carry.slope
    lengths = None
    b = scenario.bird
    if xz:
        cp = math.cos(carry.slope)
        lengths = (phase.pallet.L_t if phase.pallet.L_t is not None else
                   (carry.plan_lengths[0] if carry.plan_lengths else (b.L[0] + b.L[1] + b.L[2]) * cp),
                   phase.pallet.L_b if phase.pallet.L_b is not None else
                   (carry.plan_lengths[1] if carry.plan_lengths else b.L[3] * cp))
        if abs(lengths[0]) < MIN_PLAN_LEG:
            raise InputError(f"phase[{idx}].L_t", f"the leg's plan projection from the previous phase's end is "
                                                  f"{lengths[0]:.3g} m, degenerate: give L_t and L_b (m)")
    note = "plastic map of the velocities onto the new phase's constraints"
    extra = {}
    moving = phase.motion is not None          # a motion law: the pallet is at rest before the start
    if phase.initial == "rest":                # the resting posture (bxopt.hybrid.posture)
        mode, phi = _rest_posture(scenario, phase, idx, theta0, T, carry, lengths, backend)
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = np.asarray(model.init(phi, (0.0, 0.0, 0.0, 0.0), at_rest(model, p, phase))).ravel()
        if not moving:
            return model, mode, x0, theta0, lengths
        note = "the resting posture with the pallet at rest, then " + note
    elif phase.initial is not None:
        mode = modes[0]
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = np.asarray(model.init(phase.initial.phi, phase.initial.dphi, at_rest(model, p, phase))).ravel()
        if phase.initial.dq is not None:            # the velocities as printed (DAE path only)
            if xz or scenario.solver.formulation == "compiled":
                raise InputError(f"phase[{idx}].initial.dq", "printed velocities need a side-plane phase (F1, SF2b) "
                                 "on solver.formulation = \"dae\" (the compiled engine's joint angles cannot "
                                 "hold velocities off the constraints)")
            x0[model.nq:] = phase.initial.dq
        if not xz:
            check_initial(phase, idx, x0)
        if phase.contact.model != "none":
            g0 = float(model.mech(x0, p, 0.0)[6])
            if g0 < 0 and xz:
                w = phase.pallet.walls
                raise InputError(f"phase[{idx}].walls",
                                 f"the sidewalls ({w[0]:g}, {w[1]:g}) m leave the body {-g0 * 1e3:.2f} mm inside one "
                                 f"at the phase's start (body half-width c = {b.c:g} m); widen the walls or "
                                 "change initial.phi_deg")
            if g0 < 0:
                raise InputError(f"phase[{idx}].initial.phi_deg",
                                 f"the body starts {-g0 * 1e3:.2f} mm inside the shackle surface; choose angles "
                                 "with the body clear of it (gap >= 0)")
        if not moving:
            return model, mode, x0, theta0, lengths
        note = "the given state with the pallet at rest, then " + note
    elif xz and carry.plane == "XY":
        mode = modes[0]
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = plan_start_state(model, carry.x, at_rest(model, p, phase), carry.yaw)
        note = "XY -> SF-2a: side-plane chain projected on the horizontal, horizontal velocities kept, " + note
        full = (b.L[0] + b.L[1] + b.L[2]) * math.cos(carry.slope)
        if phase.pallet.L_t is None and abs(lengths[0]) < 0.25 * full:
            extra = {"warning": f"the projected leg L_t = {lengths[0] * 1e3:.1f} mm is short against its "
                                f"extended {full * 1e3:.0f} mm: the plan view's leg is nearly degenerate; "
                                "consider giving L_t and L_b in the SF2a phase"}
    elif not xz and carry.plane == "XZ":
        mode = carry.mode_side if carry.mode_side in modes else modes[0]
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        nqs = carry.x_side.size // 2
        x0 = corotate(np.concatenate([carry.x_side[:nqs], np.zeros(nqs)]), 0.0 if moving else phase.omega)
        xp = carry.x
        extra = {"dropped_plan_swing": {"beta1_rad": float(xp[4]), "beta4_rad": float(xp[6]),
                                        "note": "SF-2a's plan-view swing is not carried into the side plane"}}
        note = ("SF-2a -> XY: last side-plane configuration, at rest relative to the pallet and carried by "
                "its rotation, " + note)
    else:
        mode = carry.mode if carry.mode in modes else modes[0]
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = carry.x
        if not xz and not moving:
            x0 = corotate(x0, phase.omega - carry.omega)
            note = "velocities relative to the pallet kept, its change of rate superposed as a rigid motion; " + note
    if moving:
        step = ("; its constant rate starts with a velocity step, applied as this plastic impact"
                if phase.motion.law == "constant-rate" else "")
        note = f"pallet at rest before the {phase.motion.law} motion law{step}; " + note
    if mode in ("slide", "wall_left", "wall_right"):
        x0 = apply_flatten(model, x0, p, 0.0)
    T_before = float(model.mech(x0, at_rest(model, p, phase) if moving else p, 0.0)[4])
    x0, Lam = apply_impact(model, x0, p, 0.0)
    T_after = float(model.mech(x0, p, 0.0)[4])
    events.append({"kind": "phase_start", "phase": phase.name, "t": t_start,
                   "impulse_toe_Ns": [float(Lam[0]), float(Lam[1])],
                   "T_before_J": T_before, "T_after_J": T_after,
                   "energy_removed_J": T_before - T_after, "note": note, **extra})
    rel = [(i, tg) for i, (k, tg) in enumerate(model.events) if k == "release" and tg in modes]
    if rel and phase.contact.min_dwell <= 0.0 and release_indicator(model, rel[0][0], x0, p) < 0:
        # continued in contact with a normal force that pulls: the body leaves at once
        mode = rel[0][1]
        events.append(release_record(phase, mode, t_start))
        model, p = backend.model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
    return model, mode, x0, theta0, lengths


def _rest_posture(scenario, phase, idx, theta0, T, carry, lengths, backend):
    """(mode, the four init angles) of the phase's resting posture: static equilibrium on
    the pallet held at its start angle (``bxopt.hybrid.posture``), the joints' rest angles as the
    guess."""
    from .posture import rest_posture

    modes = ["free", "slide"] if "slide" in phase_modes(phase) else ["free"]
    model, p = backend.model_and_params(scenario, phase, "free", theta0, T, carry.yaw, carry.slope, lengths)
    p = p.copy()
    p[model.index("omega")] = 0.0                      # the pallet held still
    j = scenario.joints
    guess = (phase.pallet.rest if kind_of(phase).plane == "XZ" else j.rest)
    specs = {m: model_spec(scenario, phase, m) for m in modes}
    post = rest_posture(specs, p, np.asarray(guess, dtype=float), phase.contact.model, f"phase[{idx}].initial")
    return post.mode, post.angles()


def at_rest(model, p: np.ndarray, phase: Phase) -> np.ndarray:
    """p with the pallet at rest at the phase's start (the constant-rate motion law's
    omega = 0; the finite-acceleration laws start at rest by themselves)."""
    if phase.motion is None or phase.motion.law != "constant-rate":
        return p
    p = p.copy()
    p[model.index("omega")] = 0.0
    return p


def motion_stop(scenario, prev, st, theta0, T, x, mode, events, t_global, yaw, slope, plan, backend):
    """The motion's stop at the start of the dwell stage ``st`` after the stage ``prev`` =
    (phase, duration): (state, mode, energy removed J). The kinetic energy before is the
    moving stage's (T depends on the pallet's rate through the rods' velocities)."""
    m0, p0 = backend.model_and_params(scenario, prev[0], mode, theta0, prev[1], yaw, slope, plan)
    T_before = float(m0.mech(x, p0, 1.0)[4])
    model, p = backend.model_and_params(scenario, st, mode, theta0, T, yaw, slope, plan)
    xp, Lam = apply_impact(model, x, p, 0.0)
    released = False
    if model.normal_index is not None and Lam[model.normal_index] < 0:
        mode, released = phase_modes(st)[0], True
        model, p = backend.model_and_params(scenario, st, mode, theta0, T, yaw, slope, plan)
        xp, Lam = apply_impact(model, x, p, 0.0)
    T_after = float(model.mech(xp, p, 0.0)[4])
    events.append({"kind": "motion_stop", "phase": st.name, "t": t_global, "law": st.motion.law,
                   "impulse_toe_Ns": [float(Lam[0]), float(Lam[1])], "T_before_J": T_before, "T_after_J": T_after,
                   "energy_removed_J": T_before - T_after, "released": released,
                   "note": "the pallet stops: plastic map of the velocities onto the dwell's constraints"})
    return xp, mode, T_before - T_after


def end_rate(phase: Phase) -> float:
    """The pallet's rate at a phase's end, rad/s: omega, or 0 after a motion law's stop
    (a constant rate without a dwell ends moving)."""
    m = phase.motion
    if m is None:
        return phase.omega
    return m.travel / m.time if (m.law == "constant-rate" and not phase.dwell) else 0.0
