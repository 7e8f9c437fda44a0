"""The phase loop: ``simulate(scenario)`` chains a scenario's phases into one Trajectory.

``simulate`` is a pure function from parameters to results. For each phase it asks the
phase's backend (``bxopt.backends``: IDAS for "dae" and "joint-ode", the compiled engine
for "compiled") for the start state (``bxopt.hybrid.start``: the maps from the previous
phase's end, the given state or the resting posture), runs the phase (a motion law's
stages: motion, stop, dwell, ``bxopt.hybrid.cycle``), and joins the segments: cumulative
work, the energy that events removed, the energy residual. The head swing and the
thesis's Fc1 readings are added at the end.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from .backends import backend_for
from .backends.base import CONTROL, STOP_REQUESTS, PhaseFailure, RunControl, Segment, Stopped, request_stop
from .backends.compiled import util
from .errors import RunInterrupted, SolverError, Status, TransitionError
from .hybrid.cycle import stages
from .hybrid.phases import kind_of, phase_duration
from .hybrid.start import Carry, end_rate, motion_stop, start_state
from .model import forces
from .model.channels import CHANNELS
from .model.head import head_point, response_recurrence
from .params import Phase, Scenario
from .results import Channels, PhaseInfo, Rows, Trajectory, concat

__all__ = ["EXTRA_UNITS", "PhaseStart", "STOP_REQUESTS", "request_stop", "simulate"]

_SOLVER_HINT = ("loosen solver.reltol/abstol, raise solver.max_steps, or check the initial state and the "
                "joint stiffness")

EXTRA_UNITS = {"E_res": "J", "W_events": "J"}
_UNITS = dict(CHANNELS, **EXTRA_UNITS)


def _run_stages(scenario: Scenario, phase: Phase, theta0: float, x0: np.ndarray, mode: str, events: list,
                t_global0: float, yaw: float, slope: float, plan, backend) -> tuple[list[Segment], str]:
    """A phase with a motion law (``bxopt.hybrid.cycle``): the motion stage, the stop, the dwell
    stage, as one phase's segments (phase-local times). The stop maps the velocities by a
    plastic impact onto the dwell's constraints (the pallet at rest); where the body lies
    on the surface and that impact would pull it, onto the free chain's instead (a release
    at the stop)."""
    segs: list[Segment] = []
    t_off, x, loss = 0.0, x0, 0.0
    prev = None
    for k, (st, T) in enumerate(stages(phase)):
        if k:
            try:
                x, mode, loss = motion_stop(scenario, prev, st, theta0, T, x, mode, events, t_global0 + t_off, yaw,
                                            slope, plan, backend)
            except TransitionError as e:
                raise PhaseFailure(segs, t_global0 + t_off, t_global0 + t_off, f"the motion's stop map failed: {e}",
                                    mode) from None
        try:
            part, mode = backend.run_phase(scenario, st, theta0, T, x, mode, events, t_global0 + t_off, yaw=yaw,
                                           slope=slope, plan=plan)
        except PhaseFailure as f:
            for sg in f.segs:
                sg.t = sg.t + t_off
            f.segs = segs + f.segs
            raise
        if k:
            part[0].loss_before = loss
        for sg in part:
            sg.t = sg.t + t_off
        segs += part
        x = part[-1].x_end
        t_off += T
        prev = (st, T)
    return segs, mode


def _segments_to_trajectory(segs: list[Segment], phase: Phase, t_global0: float, w_off: np.ndarray,
                            e_off: float, stats: dict, sdict: Mapping, status: Status = Status.OK,
                            message: str = "ok") -> Trajectory:
    """Join a phase's segments: cumulative work, event losses and the energy residual
    (in the phase's matrix that the segments' channels tile, if they do: the compiled
    loop's, whose works are then offset in place)."""
    names = list(segs[0].ch)
    nc = len(names)
    M = _tiled(segs, nc)
    if M is None:
        mats = [sg.mat if sg.mat is not None else np.array([sg.ch[n] for n in names]) for sg in segs]
        M = np.empty((nc + 2, sum(m.shape[1] for m in mats)))     # the channels, then W_events and E_res
        np.concatenate(mats, axis=1, out=M[:nc])
    # each segment's works start at 0: offset them by w_off and the earlier segments' ends;
    # the energy that the events removed, summed likewise (a phase has a few segments)
    wd, wi = M[names.index("W_diss")], M[names.index("W_in")]
    od, oi, ev = float(w_off[0]), float(w_off[1]), e_off
    a = 0
    for k, sg in enumerate(segs):
        b = a + sg.t.size
        if k:
            ev += sg.loss_before
        wd[a:b] += od
        wi[a:b] += oi
        M[nc, a:b] = ev
        od, oi = float(wd[b - 1]), float(wi[b - 1])
        a = b
    cols = names + ["W_events", "E_res"]
    ch = Rows(cols, M)
    # E_res = (E - E0) + (W_diss - W_diss0) - (W_in - W_in0) + (W_events - W_events0), in place
    res, tmp = M[nc + 1], np.empty(a)
    T, V, we = ch["T"], ch["V"], M[nc]
    np.add(T, V, out=res)
    res -= T[0] + V[0]
    res += np.subtract(wd, wd[0], out=tmp)
    res -= np.subtract(wi, wi[0], out=tmp)
    res += np.subtract(we, we[0], out=tmp)
    t = t_global0 + np.concatenate([sg.t for sg in segs])
    info = PhaseInfo(phase.name, phase.kind, float(t[0]), float(t[-1]), stats)
    return Trajectory(t, np.full(len(t), phase.name), ch, dict(_UNITS), [info], status=status, message=message,
                      scenario=sdict, stacked=(cols, M))   # concat stacks in one copy


def _tiled(segs: list[Segment], nc: int) -> np.ndarray | None:
    """The matrix (nc + 2 rows) whose first nc rows the segments' channels tile in order
    (``Segment.block``), or None."""
    first = segs[0].block
    if first is None or first[0].shape[0] != nc + 2:
        return None
    M, a = first[0], 0
    for sg in segs:
        blk = sg.block
        if blk is None or blk[0] is not M or blk[1] != a:
            return None
        a = blk[2]
    return M if a == M.shape[1] else None


@dataclass(frozen=True)
class PhaseStart:
    """A phase's start as ``simulate`` used it: its index, the start mode and full state x0
    (SI), the simulated duration T (s), the start values of its p (theta0, yaw, slope in
    rad; plan: SF-2a's (L_t, L_b) in m or None) and the global start time (s). The public
    phase API (``bxopt.design``) is built on it."""

    index: int
    phase: Phase
    mode: str
    x0: np.ndarray
    T: float
    theta0: float
    yaw: float
    slope: float
    plan: tuple[float, float] | None
    t_start: float


def simulate(scenario: Scenario, *, progress: Callable[[str], None] | None = None,
             on_phase_start: Callable[[PhaseStart], None] | None = None) -> Trajectory:
    """Simulate all phases of ``scenario`` in order.

    Each phase starts from its ``initial`` state, or else from the previous phase's end
    by the mappings of ``bxopt.hybrid.start``; ``on_phase_start`` (if given) is called with
    each phase's ``PhaseStart`` before it is integrated. Raises InputError for inconsistent initial data
    or a run above its limits (``bxopt.plausibility.check_run_size``, before any
    integration), SolverError (with ``partial``) when IDAS fails or the run passes
    ``solver.max_wall_s``, and RunInterrupted (a KeyboardInterrupt, with the partial
    trajectory marked "incomplete") on Ctrl-C or ``request_stop``. ``progress`` gets one
    line per phase and, in a long phase, one every PROGRESS_EVERY_S seconds.
    """
    from .plausibility import check_run_size

    if not isinstance(scenario, Scenario):
        raise TypeError(f"simulate needs a bxopt Scenario (bxopt.load_scenario, scenario_from_dict), got "
                        f"{type(scenario).__name__}")
    check_run_size(scenario)
    STOP_REQUESTS.clear()
    token = CONTROL.set(RunControl(progress, scenario.solver.max_wall_s))
    acc: dict = {"parts": [], "events": [], "at": (scenario.phases[0].name, 0.0)}
    try:
        return _simulate(scenario, progress, acc, on_phase_start)
    except RunInterrupted:
        raise
    except KeyboardInterrupt:       # outside a phase's integration (between phases, progress)
        partial = concat(acc["parts"], events=acc["events"]) if acc["parts"] else None
        raise _stopped_error(*acc["at"], "interrupted (Ctrl-C)", True, partial) from None
    finally:
        CONTROL.reset(token)


def _stopped_error(phase: str, t: float, reason: str, signal: bool, partial) -> Exception:
    """RunInterrupted (a signal) or SolverError (a limit), with the partial trajectory
    marked "incomplete"."""
    if partial is not None:
        partial = replace(partial, status=Status.INTERRUPTED, message=f"stopped in phase {phase} at t = {t:.6g} s: "
                                                                       f"{reason}")
    if signal:
        return RunInterrupted(phase, t, reason, partial)
    return SolverError(phase, t, reason, "raise solver.max_wall_s or run a shorter scenario (the partial "
                       "trajectory up to the stop is kept)", partial)


def _simulate(scenario: Scenario, progress, acc: dict, on_phase_start=None) -> Trajectory:
    from .config import ScenarioRecord

    sdict = ScenarioRecord(scenario)        # its dict form, built if a reader asks (summary.json)
    runs_on: dict = {}
    for ph in scenario.phases:
        runs_on.setdefault(backend_for(scenario, ph), []).append(ph)
    for be, phs in runs_on.items():
        be.prepare(scenario, phs)
    parts: list[Trajectory] = acc["parts"]       # shared with simulate(): kept on an interrupt
    events: list[dict] = acc["events"]
    carry = Carry(slope=scenario.shackle.theta)
    t_start = 0.0
    w_off = np.zeros(2)
    e_off = 0.0
    for idx, phase in enumerate(scenario.phases):
        acc["at"] = (phase.name, t_start)
        xz = kind_of(phase).plane == "XZ"
        backend = backend_for(scenario, phase)
        T = phase_duration(phase, carry.slope)
        n_ev0 = len(events)
        ctl = CONTROL.get()
        try:
            if ctl is not None:
                ctl.check()
            try:
                model, mode, x0, theta0, lengths = start_state(scenario, phase, idx, carry, T, events, t_start,
                                                                backend)
            except TransitionError as e:
                partial = concat(parts, events=events) if parts else None
                raise SolverError(phase.name, t_start, f"the start map failed: {e}", _SOLVER_HINT, partial) from None
            if on_phase_start is not None:
                on_phase_start(PhaseStart(idx, phase, mode, np.array(x0, dtype=float), T, theta0, carry.yaw,
                                          carry.slope, lengths, t_start))
            t0 = time.perf_counter()
            if phase.motion is not None:
                segs, mode_end = _run_stages(scenario, phase, theta0, x0, mode, events, t_start, carry.yaw,
                                             carry.slope, lengths, backend)
            else:
                segs, mode_end = backend.run_phase(scenario, phase, theta0, T, x0, mode, events, t_start,
                                                   yaw=carry.yaw, slope=carry.slope, plan=lengths)
        except (KeyboardInterrupt, Stopped) as e:
            partial = concat(parts, events=events) if parts else None
            sig = isinstance(e, KeyboardInterrupt) or e.signal
            raise _stopped_error(phase.name, t_start, "interrupted (Ctrl-C)" if isinstance(e, KeyboardInterrupt)
                                 else e.reason, sig, partial) from None
        except PhaseFailure as f:
            if f.stopped is not None:
                done = parts + ([_segments_to_trajectory(f.segs, phase, t_start, w_off, e_off, {"error": f.reason},
                                                         sdict)] if f.segs else [])
                partial = concat(done, events=events) if done else None
                raise _stopped_error(phase.name, f.ta, f.reason, f.stopped.signal, partial) from None
            part = _segments_to_trajectory(
                f.segs, phase, t_start, w_off, e_off, {"error": f.reason}, sdict, status=f.status,
                message=(f"the integrator failed in phase {phase.name} ({f.mode} mode) between t = {f.ta:.6g} s and "
                         f"{f.tb:.6g} s: {f.reason}"))
            partial = concat(parts + [part], events=events)
            raise SolverError(phase.name, f.ta, f.reason, _SOLVER_HINT, partial) from None
        wall = time.perf_counter() - t0
        stats = {"wall_s": wall, "segments": len(segs),
                 "nsteps": sum(sg.stats.get("nsteps", 0) for sg in segs),
                 "nfevals": sum(sg.stats.get("nfevals", 0) for sg in segs),
                 "events": len(events) - n_ev0}
        part = _segments_to_trajectory(segs, phase, t_start, w_off, e_off, stats, sdict)
        parts.append(part)
        if progress:
            progress(f"phase {phase.name}: t = {part.t[0]:.4g}..{part.t[-1]:.4g} s, {stats['nsteps']} steps, "
                     f"{stats['events']} events, {wall * 1e3:.1f} ms")
        w_off = np.array([part["W_diss"][-1], part["W_in"][-1]])
        e_off = float(part["W_events"][-1])
        t_start = float(part.t[-1])
        carry.x, carry.mode, carry.plane = segs[-1].x_end, mode_end, ("XZ" if xz else "XY")
        carry.omega = end_rate(phase)
        if xz:
            carry.yaw = float(part["theta"][-1])
        else:
            carry.slope = float(part["theta"][-1])
            carry.x_side, carry.mode_side = segs[-1].x_end, mode_end
            carry.plan_lengths = (float(part["J1x"][-1] - part["J4x"][-1]), float(part["J4x"][-1] - part["J5x"][-1]))
    traj = concat(parts, events=events)
    # the head swing and the thesis's Fc1 readings beside the toe and body forces, each
    # computed when first read (a sweep that keeps the peaks never pays for them)
    derived = Channels(traj.channels, [(HEAD_UNITS, functools.partial(_head_channels, traj, scenario)),
                                       (forces.NAMES, lambda: forces.channels(traj)[0])])
    return replace(traj, channels=derived, units={**traj.units, **HEAD_UNITS, **forces.UNITS})


#: The head swing's channels and their units.
HEAD_UNITS = dict(head_beta="rad", head_gamma="rad", head_X="m", head_Y="m", head_Z="m")


def _head_channels(traj: Trajectory, scenario: Scenario) -> dict[str, np.ndarray]:
    """Head swing (§4.6.1, eq 4-2) driven by the body's orientation in plan: the pallet's
    turn in the XY phases, beta_e in SF-2a. The neck is attached at the body's front end,
    a from the centre on the side away from the hip; in plan the head sits at
    J5 - a u(beta_e) - l u(gamma), at the body centre's height."""
    neck = scenario.head
    n = len(traj.t)
    names = traj.phase
    cuts = np.flatnonzero(names[1:] != names[:-1]) + 1      # phases are contiguous blocks
    kinds = {p.name: p.kind for p in traj.phases}
    phi_e, theta = traj["phi_e"], traj["theta"]
    beta = np.empty(n)
    yaw = 0.0
    for a, b in zip(np.r_[0, cuts].tolist(), np.r_[cuts, n].tolist()):
        if kinds[names[a]] == "SF2a":
            beta[a:b] = phi_e[a:b]
            yaw = float(theta[b - 1])
        else:                                   # the pallet's turn during each XY phase
            beta[a:b] = yaw
    t = traj.t.copy()
    t[1:] = np.maximum.accumulate(t[1:])
    keep = np.empty(n, dtype=bool)
    keep[0] = True
    np.greater(t[1:], t[:-1], out=keep[1:])             # drop duplicated event/boundary samples
    tk, bk = t[keep], beta[keep]
    h = np.diff(tk)
    slope = np.diff(bk) / h
    lib = util()
    g_u, _ = response_recurrence(h, bk, slope, neck.k / neck.J, neck.b / neck.J, float(bk[0]), float(slope[0]),
                                 lib.linrec2 if lib is not None else None)
    gamma = np.interp(t, tk, g_u)
    # the hip lies along +u(beta) from the centre (J5 = J4 - L_b u(beta_e)), so the front
    # of the body, where the neck sits, is along u(beta + pi), and so is the neck at rest;
    # in plan (X, Z) the head is centre + a u(beta + pi) + l u(gamma + pi), at the centre's Y
    H = head_point(np.column_stack([traj["J5X"], traj["J5Y"], traj["J5Z"]]), beta + np.pi, gamma + np.pi,
                   scenario.bird.a, neck.l)
    hx, hy, hz = H.T.copy()
    return dict(head_beta=beta, head_gamma=gamma, head_X=hx, head_Y=hy, head_Z=hz)
