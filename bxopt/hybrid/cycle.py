"""The machine cycle: a turning phase's motion law, its stop and dwell, the line's rate.

A phase with a ``Motion`` (``bxopt.params``) starts with the pallet at rest, turns it by
``travel`` in ``time`` s along a law of ``bxopt.model.laws.MOTION_LAWS``, stops and holds it for
``dwell`` s. The simulator runs it in two stages with the same model and parameter vector
(only the stage's entries differ): the motion on [0, time] and the dwell on [time,
time + dwell]. Between them the stop's velocity step (the constant rate's; zero for the
finite-acceleration laws) is a plastic impact on the bird, like the step at the start.

Here: resolving a scenario's motions (default travel, time from the omega shorthand,
duration), the model spec and p entries of a phase's law, and the cycle's summary.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from ..errors import InputError

#: A ``bxopt.params.Phase`` (not imported: params resolves its motions through this module).
Phase = Any

#: Default dwell after a motion law's stop, s (the choice: docs/model.md, "The machine cycle").
DEFAULT_DWELL = 0.2

#: Slack of the check that an SF2b motion ends at or below vertical, rad.
VERTICAL_TOL = 1e-9


def resolve_motions(phases: tuple[Phase, ...], slope0: float) -> tuple[Phase, ...]:
    """The phases with every motion made concrete: SF2b's default travel (from the slope
    it starts at to vertical), the time from the omega shorthand (travel / omega, then
    omega = 0), the default dwell, and duration = time + dwell. slope0: the shackle's
    initial slope, rad; each phase's start slope follows from the ones before it."""
    out = []
    slope = slope0
    for k, ph in enumerate(phases):
        where = f"phase[{k}]"
        m = ph.motion
        if m is None:
            if ph.kind == "SF2b" and slope < math.pi / 2 and ph.omega > 0:
                slope += ph.omega * min(ph.duration, (math.pi / 2 - slope) / ph.omega)
            out.append(ph)
            continue
        travel = m.travel
        if ph.kind == "SF2b":
            room = math.pi / 2 - slope
            if travel is None:
                if room <= 0:
                    raise InputError(f"{where}.motion.travel_deg",
                                     f"the shackle starts at {math.degrees(slope):.4g} deg, at or past vertical")
                travel = room
            elif travel > room + VERTICAL_TOL:
                raise InputError(f"{where}.motion.travel_deg",
                                 f"must be in (0, {math.degrees(room):.6g}] (from the start slope "
                                 f"{math.degrees(slope):.4g} deg to vertical), got {math.degrees(travel):.6g}")
            slope += travel
        time = m.time if m.time is not None else travel / ph.omega
        dwell = DEFAULT_DWELL if ph.dwell is None else ph.dwell
        try:
            out.append(replace(ph, motion=replace(m, travel=travel, time=time), omega=0.0, dwell=dwell,
                               duration=time + dwell))
        except InputError as e:
            raise InputError(e.field.replace("phase", where, 1), e.message) from None
    return tuple(out)


def motion_spec(phase: Phase) -> dict:
    """The ModelSpec fields of a phase's shackle law: the constant rate (with or without a
    motion) is theta0 + omega t; the other laws have their own p entries."""
    m = phase.motion
    if m is None or m.law == "constant-rate":
        return {}
    return {"shackle_law": m.law, "n_motion": len(m.coeffs)}


def motion_params(phase: Phase, theta0: float) -> dict:
    """The p entries of a phase's motion law in its stage (``phase.motion.stage``), theta0
    (rad) being the pallet's angle at the phase's start: the constant rate's omega =
    travel / time (in the dwell omega = 0 and theta0 + travel); the other laws' travel,
    t_motion, hold (1 in the dwell) and the servo's coefficients mc0.."""
    m = phase.motion
    if m is None:
        return {}
    dwell = m.stage == "dwell"
    if m.law == "constant-rate":
        return {"omega": 0.0, "theta0": theta0 + m.travel} if dwell else {"omega": m.travel / m.time}
    vals = {"travel": m.travel, "t_motion": m.time, "hold": 1.0 if dwell else 0.0}
    vals.update({f"mc{j}": c for j, c in enumerate(m.coeffs)})
    return vals


def stages(phase: Phase) -> list[tuple[Phase, float]]:
    """(stage phase, stage duration s) in order: the motion, then the dwell if any."""
    m = phase.motion
    if m is None:
        raise ValueError("a phase without a motion law has no stages")
    out = [(phase, m.time)]
    if phase.dwell > 0:
        out.append((replace(phase, motion=replace(m, stage="dwell")), phase.dwell))
    return out


def cycle_summary(traj) -> dict:
    """The run as a machine cycle (from its Trajectory and resolved scenario): each phase's
    duration, motion law, motion time and dwell, and the run's duration against the line's
    cycle time 60 / birds_per_minute (when ``[line]`` gives it)."""
    sc = traj.scenario or {}
    phases = []
    for info, ph in zip(traj.phases, sc.get("phases", [])):
        m = ph.get("motion") or {}
        law = m.get("law")
        phases.append({"phase": info.name, "duration_s": info.t_end - info.t_start, "law": law,
                       "motion_time_s": m.get("time"), "dwell_s": ph.get("dwell") or 0.0,
                       "velocity_steps": (law == "constant-rate") if law else None})
    t_end = float(traj.t[-1] - traj.t[0]) if len(traj) else 0.0
    out = {"duration_s": t_end, "phases": phases}
    bpm = (sc.get("line") or {}).get("birds_per_minute")
    if bpm:
        ct = 60.0 / bpm
        out.update(birds_per_minute=bpm, cycle_time_s=ct, duration_over_cycle_time=t_end / ct,
                   fits_cycle_time=bool(t_end <= ct + 1e-12))
    return out
