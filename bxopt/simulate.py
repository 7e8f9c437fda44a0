"""IDAS set-up, consistent initialization, the hybrid event loop and the phase loop.

``simulate(scenario)`` is a pure function from parameters to results: it builds (or
takes from the cache) one model per structural spec and mode, packs every number into
the integrator's parameter vector p, and runs the phases in order.

Hybrid runs (contact = "rigid") switch between the modes "free" and "slide". Events
are located by our own root refinement on IDAS re-integrations, not by CasADi's event
support (see docs/model.md: CasADi's transition maps cannot change the constraint set,
fire on one crossing direction only, and need indicators free of z, while the release
indicator N is a multiplier). A sign change of the indicator between two output points
is bracketed and refined by the Illinois method, each trial integrating from the left
output point with the same built integrator (time offset and length are parameters).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from . import fast, forces, transitions
from . import kinematics as kin
from .cycle import motion_spec, stages
from .dynamics import CHANNELS, ModelSpec, build_model
from .errors import (
    COMPILED_EVENT_LIMIT,
    InputError,
    RunInterrupted,
    SolverError,
    Status,
    TransitionError,
    sundials_reason,
)
from .lagrange import Model
from .param_vector import param_values
from .params import MIN_PLAN_LEG, Phase, Scenario
from .plan import IDX_BE
from .results import PhaseInfo, Trajectory, concat

#: Tolerances of the check of a given J5 / phi_e against the forward kinematics:
#: tables print J5 to 1 mm and angles to 0.01 deg, so 2 mm and 0.5 deg are generous.
J5_CHECK_TOL = 2e-3
PHIE_CHECK_TOL = math.radians(0.5)
#: Event time tolerance, s (far below any output step), and the refinement's limit.
EVENT_T_TOL = 1e-10
EVENT_MAX_ITER = 60
#: Newton tolerance of the flattening projection and its iteration limit (bxopt.transitions).
PROJECTION_TOL = transitions.PROJECTION_TOL
PROJECTION_MAXIT = transitions.PROJECTION_MAXIT

_SOLVER_HINT = ("loosen solver.reltol/abstol, raise solver.max_steps, or check the initial state and the "
                "joint stiffness")
#: The release re-arm rule (both backends): after a release, the touch-down back into the
#: mode just left is armed only once its gap has reached REARM_GAP at a sample point (an
#: output point; the compiled engine also checks its step ends), and until then fires only
#: on a penetration deeper than REARM_GAP, m. Far above the located gap's error at a
#: release (~1e-10 m), far below the body's scale: a body released on the surface does not
#: touch down again at once, and a real re-contact is still caught.
REARM_GAP = 1e-7

#: Output samples per integrator call in a long phase (DAE and joint-ode paths): between
#: the calls a run reports progress, checks solver.max_wall_s and can be stopped (Ctrl-C)
#: keeping what it computed. Shorter phases are integrated in one call.
CHUNK_SAMPLES = 2000
#: Least time between two progress lines of a long phase, s.
PROGRESS_EVERY_S = 5.0

EXTRA_UNITS = {"E_res": "J", "W_events": "J"}
_UNITS = dict(CHANNELS, **EXTRA_UNITS)


def model_spec(scenario: Scenario, phase: Phase, mode: str = "free") -> ModelSpec:
    """The structural spec a phase needs in a given mode."""
    law = motion_spec(phase)
    if phase.kind == "SF2a":
        return ModelSpec(joint_law="linear", mode=mode, plane="XZ", **law)
    f = phase.finger
    if f.profile == "table":
        return ModelSpec(joint_law=scenario.joints.law, finger="table", n_table=len(f.times), mode=mode, **law)
    if f.profile == "raised-cosine":
        return ModelSpec(joint_law=scenario.joints.law, finger=f.profile, mode=mode, **law)
    return ModelSpec(joint_law=scenario.joints.law, mode=mode, **law)


def phase_modes(phase: Phase) -> tuple[str, ...]:
    """The modes a phase can be in, by its contact model."""
    if phase.kind == "SF2a":
        return ("free", "wall_left", "wall_right") if phase.contact.model == "rigid" else ("free",)
    return {"none": ("free",), "rigid": ("free", "slide"), "compliant": ("compliant",)}[phase.contact.model]


def phase_duration(phase: Phase, theta0: float) -> float:
    """Simulated duration, s: SF2b stops at vertical (theta = 90 deg) if that comes first;
    a phase with a motion law lasts its motion time and dwell."""
    if phase.motion is not None:
        return phase.duration
    if phase.kind == "SF2b":
        if theta0 >= math.pi / 2:
            raise InputError("phase.kind", f"SF2b needs the shackle below vertical at its start, it is at "
                                           f"{math.degrees(theta0):.3g} deg")
        return min(phase.duration, (math.pi / 2 - theta0) / phase.omega)
    return phase.duration


def pack_params(model: Model, scenario: Scenario, phase: Phase, theta0: float, T: float,
                t_off: float = 0.0, yaw: float = 0.0, slope: float | None = None,
                plan: tuple[float, float] | None = None) -> np.ndarray:
    """The parameter vector p of ``model`` for one phase (SI units); the integrator covers
    phase-local times t_off .. t_off + T. theta0 is the phase's initial shackle slope
    (XY) or pallet turn (SF-2a), rad; yaw the pallet's turn about the vertical axis
    during an XY phase (after an SF-2a), rad. The entries and their values are declared
    once in ``bxopt.param_vector.PARAMS`` (the motion laws' by ``bxopt.cycle``)."""
    vals = param_values(model.spec, scenario, phase, theta0, T, t_off=t_off, yaw=yaw, slope=slope, plan=plan)
    # other modules' entry families join here, one call each (e.g. the motion laws':
    # vals.update(motion_params(phase, theta0))); declare them with param_vector.register
    return np.array([vals[n] for n in model.names], dtype=float)


def with_interval(model: Model, p: np.ndarray, t_off: float, T: float) -> np.ndarray:
    """p with the integration interval set to [t_off, t_off + T] (phase-local, s)."""
    p = p.copy()
    p[model.index("t_off")] = t_off
    p[model.index("T")] = T
    return p


def output_grid(T: float, dt: float) -> np.ndarray:
    """Normalized grid s in [0, 1] with spacing <= dt / T, ending exactly at 1."""
    n = max(1, int(math.ceil(T / dt - 1e-9)))
    return np.linspace(0.0, 1.0, n + 1)


def _check_initial(phase: Phase, idx: int, x0: np.ndarray) -> None:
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


def integrate(model: Model, p: np.ndarray, x0: np.ndarray, grid: np.ndarray, reltol: float,
              abstol: float, max_steps: int = 20000, jit: bool = False, calc_ic: bool = True) -> dict:
    """One IDAS run over the normalized grid. Returns x, W (quadratures) at every grid
    point (shape (n, .)) and the solver statistics. Raises RuntimeError on IDAS failure.

    z0 is the exact KKT solution at x0. IDACalcIC (``calc_ic``) then only refines x'; its
    line search can fail from such a consistent state, and a start without it can fail
    its first error test: each is tried when the other fails."""
    z0 = np.asarray(model.z_init(x0, p, grid[0])).ravel()
    t0 = time.perf_counter()
    F = model.integrator(tuple(grid), reltol, abstol, max_steps, jit, calc_ic=calc_ic)
    try:
        with _quiet_stderr():   # SUNDIALS prints its failure; the retry below handles it
            r = F(x0=x0, z0=z0, p=p)
    except RuntimeError:
        F = model.integrator(tuple(grid), reltol, abstol, max_steps, jit, calc_ic=not calc_ic)
        with _quiet_stderr():   # its failure is raised as RuntimeError with the reason
            r = F(x0=x0, z0=z0, p=p)
    wall = time.perf_counter() - t0
    X = np.hstack([x0[:, None], np.asarray(r["xf"])])
    W = np.hstack([np.zeros((2, 1)), np.asarray(r["qf"])])
    st = F.stats()
    stats = {"wall_s": wall, "nsteps": int(st.get("nsteps", 0)), "nfevals": int(st.get("nfevals", 0)),
             "nlinsetups": int(st.get("nlinsetups", 0)), "netfails": int(st.get("netfails", 0))}
    return {"x": X.T, "W": W.T, "stats": stats}


@contextmanager
def _quiet_stderr():
    """Silence the C-level stderr (SUNDIALS's own messages) for a call that has a fallback."""
    import os
    import sys

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):   # no real stderr (e.g. captured): nothing to do
        yield
        return
    saved = os.dup(fd)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(null, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(null)


#: Public name of the stderr silencer (batch and sweep workers keep SUNDIALS's lines off stderr).
quiet_stderr = _quiet_stderr


def _integrate_partial(integ, model, p, x0, grid, reltol, abstol, max_steps, n_seg=16):
    """After a failure: integrate segment by segment with ``integ`` (``integrate`` or
    ``fast.integrate``) to keep what succeeds. Returns (the result up to the last good
    grid point, the failing segment's bounds in s)."""
    edges = np.unique(np.linspace(0, len(grid) - 1, n_seg + 1).astype(int))
    xs, ws = [x0[None, :]], [np.zeros((1, 2))]
    x = x0
    wacc = np.zeros(2)
    for a, b in zip(edges[:-1], edges[1:]):
        try:
            r = integ(model, p, x, grid[a:b + 1], reltol, abstol, max_steps)
        except RuntimeError:
            return {"x": np.vstack(xs), "W": np.vstack(ws)}, grid[a], grid[b]
        xs.append(r["x"][1:])
        ws.append(r["W"][1:] + wacc)
        wacc = wacc + r["W"][-1]
        x = r["x"][-1]
    return {"x": np.vstack(xs), "W": np.vstack(ws)}, grid[-1], grid[-1]


@dataclass
class _Control:
    """A run's progress callback, start and wall-clock limit (``simulate`` sets it)."""

    progress: Callable[[str], None] | None
    max_wall_s: float
    t0: float = field(default_factory=time.perf_counter)
    last: float = field(default_factory=time.perf_counter)

    def check(self) -> None:
        if STOP_REQUESTS:
            raise _Stopped(STOP_REQUESTS[-1], signal=True)
        if time.perf_counter() - self.t0 > self.max_wall_s:
            raise _Stopped(f"the run exceeded solver.max_wall_s = {self.max_wall_s:g} s", signal=False)

    def report(self, msg: str) -> None:
        now = time.perf_counter()
        if self.progress and now - self.last >= PROGRESS_EVERY_S:
            self.last = now
            self.progress(f"{msg} ({now - self.t0:.0f} s)")


_CONTROL: ContextVar[_Control | None] = ContextVar("bxopt_run_control", default=None)
#: Reasons a stop was requested (``request_stop``; a signal handler may append): the run
#: stops at its next check (between phases, chunks of a long phase, blocks of channels).
STOP_REQUESTS: list[str] = []


def request_stop(reason: str) -> None:
    """Ask the running ``simulate`` to stop at its next check, keeping what it computed
    (safe from a signal handler: it only appends to a list)."""
    STOP_REQUESTS.append(reason)


class _Stopped(Exception):
    """A run stopped before its end (Ctrl-C or a limit); ``res`` what a phase computed."""

    def __init__(self, reason: str, signal: bool, res: dict | None = None, s_end: float = 0.0) -> None:
        super().__init__(reason)
        self.reason, self.signal, self.res, self.s_end = reason, signal, res, s_end


class _ChunkFailed(Exception):
    def __init__(self, res: dict, sa: float, sb: float, error: RuntimeError) -> None:
        super().__init__(str(error))
        self.res, self.sa, self.sb, self.error = res, sa, sb, error


def _integrate_watched(integ, model, p, x0, grid, sol, label: str, t0: float, T: float) -> dict:
    """``integ`` over ``grid``; a long grid (> CHUNK_SAMPLES) in chunks with progress lines,
    the wall-clock limit and Ctrl-C checked between them (_Stopped with what was done; a
    chunk's failure is _ChunkFailed with the partial result)."""
    n = len(grid)
    if n <= CHUNK_SAMPLES + 1:
        return integ(model, p, x0, grid, sol.reltol, sol.abstol, sol.max_steps, sol.jit)
    ctl = _CONTROL.get()
    xs, ws = [x0[None, :]], [np.zeros((1, 2))]
    wacc, x = np.zeros(2), x0
    stats: dict = {}

    def done() -> dict:
        return {"x": np.vstack(xs), "W": np.vstack(ws), "stats": stats}

    for a in range(0, n - 1, CHUNK_SAMPLES):
        b = min(a + CHUNK_SAMPLES, n - 1)
        try:
            if ctl is not None:
                ctl.check()
            r = integ(model, p, x, grid[a:b + 1], sol.reltol, sol.abstol, sol.max_steps, sol.jit)
        except KeyboardInterrupt:
            raise _Stopped("interrupted (Ctrl-C)", True, done(), float(grid[a])) from None
        except _Stopped as e:
            e.res, e.s_end = done(), float(grid[a])
            raise
        except RuntimeError as e:
            part, sa, sb = _integrate_partial(integ, model, p, x, grid[a:b + 1], sol.reltol, sol.abstol,
                                              sol.max_steps)
            xs.append(part["x"][1:])
            ws.append(part["W"][1:] + wacc)
            raise _ChunkFailed(done(), sa, sb, e) from None
        xs.append(r["x"][1:])
        ws.append(r["W"][1:] + wacc)
        wacc = wacc + r["W"][-1]
        x = r["x"][-1]
        for k, v in r["stats"].items():         # counts and times add up; the rest is the last chunk's
            stats[k] = stats.get(k, 0) + v if isinstance(v, (int, float)) and not isinstance(v, bool) else v
        if ctl is not None:
            ctl.report(f"{label}: t = {t0 + T * grid[b]:.4g} of {t0 + T:.4g} s")
    return done()


def channels(model: Model, p: np.ndarray, grid: np.ndarray, x: np.ndarray, W: np.ndarray) -> dict[str, np.ndarray]:
    """Channels at the states ``x`` (n, nx) on ``grid`` (n,). z (accelerations,
    multipliers) is recomputed from x by the exact KKT solve rather than taken from
    IDAS's interpolant, so the reported forces satisfy the equations of motion of the
    reported state to round-off."""
    n = x.shape[0]
    if n > CHUNK_SAMPLES:                   # blocks: bounded work memory, the same values
        ctl, parts = _CONTROL.get(), []
        for a in range(0, n, CHUNK_SAMPLES):
            try:
                if ctl is not None:
                    ctl.check()
                parts.append(channels(model, p, grid[a:a + CHUNK_SAMPLES], x[a:a + CHUNK_SAMPLES],
                                      W[a:a + CHUNK_SAMPLES]))
            except (KeyboardInterrupt, _Stopped) as ex:
                e = ex if isinstance(ex, _Stopped) else _Stopped("interrupted (Ctrl-C)", True)
                e.ch = {name: np.concatenate([c[name] for c in parts]) for name in CHANNELS} if parts else None
                raise e from None
            if ctl is not None:
                ctl.report(f"channels: sample {min(a + CHUNK_SAMPLES, n)} of {n}")
        return {name: np.concatenate([c[name] for c in parts]) for name in CHANNELS}
    P = np.tile(p[:, None], (1, n))
    S = np.asarray(grid)[None, :n]
    Zx = model.z_init.map(n)(x.T, P, S)
    Y = np.asarray(model.out.map(n)(x.T, Zx, P, S, W.T))
    return {name: Y[j] for j, name in enumerate(CHANNELS)}


# --------------------------------------------------------------------------- events


def impact(model, x: np.ndarray, p: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Perfectly plastic impact onto the constraints of ``model``'s mode at state x
    (``bxopt.transitions.impact``; a compiled model runs the same solve in C). Returns
    (x with v+, Lam: the impulses of every constraint, N s)."""
    if isinstance(model, Model):
        return transitions.impact_state(model, x, p, s)
    return model.impact(x, p, s)


def project(model, x: np.ndarray, p: np.ndarray, s: float) -> np.ndarray:
    """The configuration nearest to x's on ``model``'s constraint set in the kinetic-energy
    metric M(q-) (``bxopt.transitions.flatten``: Newton on the KKT system; a compiled model
    runs the same iteration in C); the velocity is left as is. TransitionError if Newton
    does not converge."""
    if isinstance(model, Model):
        return transitions.flatten_state(model, x, p, s)
    return model.project(x, p, s)


def flatten_and_impact(model, x: np.ndarray, p: np.ndarray, s: float):
    """``project`` then ``impact`` at state x (``bxopt.transitions.touchdown``): (x projected,
    x after the impact, impulses, (T, V) before, (T, V) after)."""
    if not isinstance(model, Model):
        return model.touchdown(x, p, s)
    xf = project(model, x, p, s)
    xp, Lam = impact(model, xf, p, s)
    pre, post = model.mech(x, p, s), model.mech(xp, p, s)
    return xf, xp, Lam, (float(pre[4]), float(pre[5])), (float(post[4]), float(post[5]))


@dataclass
class _Segment:
    mode: str
    t: np.ndarray                 # phase-local times
    ch: dict
    x_end: np.ndarray
    stats: dict = field(default_factory=dict)
    loss_before: float = 0.0      # energy removed by the event that starts this segment, J
    mat: np.ndarray | None = None  # the channels as rows (ch's order), when computed that way


def _indicator(model: Model, i: int, x: np.ndarray, p: np.ndarray, s: float) -> float:
    """Event indicator i of the model's mode at one state (gap in m, or N in N)."""
    return float(np.asarray(model.indicator(x, p, s)).ravel()[i])


def _armed_from(gap: np.ndarray) -> int:
    """The first sample at which a touch-down indicator after a release is armed (its gap
    has reached REARM_GAP), or len(gap)."""
    k = np.nonzero(gap >= REARM_GAP)[0]
    return int(k[0]) if k.size else gap.size


def _refine(model, i, p, x_left, t_left, t_right, f_left, f_right, sol, fallback=None, shift=0.0):
    """Illinois root refinement of the indicator (plus ``shift``) on (t_left, t_right];
    returns (t*, x*) at the bracket's non-negative end, within EVENT_T_TOL of the root (a
    release keeps N >= 0, a touch-down a gap >= 0; the compiled engine does the same).

    Each trial integrates from the left output point; if IDAS's initialization fails
    there (it can near a stick or a vanishing normal force), from ``fallback`` =
    (x, t) of the segment's start, where it succeeded before."""
    def advance(pc, dt):
        try:
            return _advance(model, pc, x_left, dt, sol)
        except RuntimeError:
            if fallback is None:
                raise
            xf, tf = fallback
            pf = with_interval(model, p, tf, t_left + dt - tf)
            return _advance(model, pf, xf, t_left + dt - tf, sol)

    a, b, fa, fb = t_left, t_right, f_left, f_right
    xa = x_left
    side = 0
    for _ in range(EVENT_MAX_ITER):
        tc = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        if not a < tc < b:
            tc = 0.5 * (a + b)
        pc = with_interval(model, p, t_left, tc - t_left)
        xc = advance(pc, tc - t_left)
        fc = _indicator(model, i, xc, pc, 1.0) + shift
        if fc < 0:
            b, fb = tc, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa, xa = tc, fc, xc
            if side == 1:
                fb *= 0.5
            side = 1
        if b - a < EVENT_T_TOL or fc == 0.0:
            break
    return a, xa


def _advance(model, p, x, dt, sol):
    """State after dt (s) from x; below 1e-12 s the state itself (the error is ~ dt |v|)."""
    if dt < 1e-12:
        return x.copy()
    return integrate(model, p, x, np.array([0.0, 1.0]), sol.reltol, sol.abstol, sol.max_steps,
                     calc_ic=False)["x"][-1]


def _work_to(model, p, res, k0, tt, t_ev, seg_start, sol):
    """The quadratures [W_diss, W_in] at the event time: those at the output point before
    it plus the integral from there (from the segment's start if that run fails)."""
    dt = t_ev - tt[k0]
    if dt < 1e-12:
        return res["W"][k0]
    try:
        pe = with_interval(model, p, tt[k0], dt)
        return res["W"][k0] + integrate(model, pe, res["x"][k0], np.array([0.0, 1.0]), sol.reltol, sol.abstol,
                                        sol.max_steps, calc_ic=False)["W"][-1]
    except RuntimeError:
        x0, t0 = seg_start
        pe = with_interval(model, p, t0, t_ev - t0)
        return integrate(model, pe, x0, np.array([0.0, 1.0]), sol.reltol, sol.abstol, sol.max_steps)["W"][-1]


def _run_phase(scenario: Scenario, phase: Phase, theta0: float, T_end: float, x0: np.ndarray, mode: str,
               events: list, t_global0: float, yaw: float = 0.0, slope: float | None = None,
               plan: tuple[float, float] | None = None) -> tuple[list[_Segment], str]:
    """Integrate one phase, switching modes at events. Returns the segments and end mode.

    With ``solver.formulation = "joint-ode"`` a side-plane phase (F1, SF2b) with contact
    "none" is integrated by the joint-angle ODE of ``bxopt.fast`` (CVODES) and its channels
    computed by mapping to the DAE's full state; contact phases (rigid, compliant) and
    SF-2a keep the DAE (IDAS)."""
    sol = scenario.solver
    if sol.formulation == "compiled" and phase.contact.model != "compliant":
        return _run_phase_compiled(scenario, phase, theta0, T_end, x0, mode, events, t_global0, yaw, slope, plan)
    out_t = T_end * output_grid(T_end, sol.output_dt)
    segs: list[_Segment] = []
    t_cur, x = 0.0, x0
    book = _Book(phase, t_global0)
    contact = phase.contact
    while True:
        model = build_model(model_spec(scenario, phase, mode))
        later = out_t[out_t > t_cur + 1e-12]
        if later.size == 0:
            break
        Tseg = T_end - t_cur
        grid = np.concatenate([[0.0], (later - t_cur) / Tseg])
        grid[-1] = 1.0
        p = pack_params(model, scenario, phase, theta0, Tseg, t_off=t_cur, yaw=yaw, slope=slope, plan=plan)
        # ---- solver.formulation "joint-ode" (bxopt.fast): the free side-plane chain as an
        #      ODE in the joint angles (CVODES); the same states, W and channels come back
        if sol.formulation == "joint-ode" and contact.model == "none" and fast.supports(model.spec):
            integ = fast.integrate
            if len(grid) <= CHUNK_SAMPLES + 1:      # build errors: not IDAS's
                fast.build_joint_ode(model.spec).integrator(tuple(grid), sol.reltol, sol.abstol, sol.max_steps,
                                                            sol.jit)
        else:
            integ = integrate
            if len(grid) <= CHUNK_SAMPLES + 1:      # build errors: not IDAS's
                model.integrator(tuple(grid), sol.reltol, sol.abstol, sol.max_steps, sol.jit)
        # ---- end of the joint-ode branch
        try:
            res = _integrate_watched(integ, model, p, x, grid, sol, f"phase {phase.name}", t_global0 + t_cur, Tseg)
        except _Stopped as e:
            res = e.res
            n = res["x"].shape[0]
            ch = channels(model, p, grid[:n], res["x"], res["W"])
            segs.append(_Segment(mode, t_cur + Tseg * grid[:n], ch, res["x"][-1], {"error": e.reason},
                                 book.pending_loss))
            t_stop = t_global0 + t_cur + Tseg * e.s_end
            raise _PhaseFailure(segs, t_stop, t_stop, e.reason, mode, stopped=e) from None
        except (RuntimeError, _ChunkFailed) as e:
            if isinstance(e, _ChunkFailed):
                res, sa, sb, e = e.res, e.sa, e.sb, e.error
            else:
                res, sa, sb = _integrate_partial(integ, model, p, x, grid, sol.reltol, sol.abstol, sol.max_steps)
            n = res["x"].shape[0]
            ch = channels(model, p, grid[:n], res["x"], res["W"])
            segs.append(_Segment(mode, t_cur + Tseg * grid[:n], ch, res["x"][-1], {"error": str(e)}, book.pending_loss))
            raise _PhaseFailure(segs, t_global0 + t_cur + Tseg * sa, t_global0 + t_cur + Tseg * sb,
                                _idas_reason(str(e)), mode) from None
        tt = t_cur + Tseg * grid
        try:
            ch = channels(model, p, grid, res["x"], res["W"])
        except _Stopped as e:
            m = len(next(iter(e.ch.values()))) if e.ch else 0
            if m:
                segs.append(_Segment(mode, tt[:m], e.ch, res["x"][m - 1], {"error": e.reason}, book.pending_loss))
            raise _PhaseFailure(segs, t_global0 + tt[max(m - 1, 0)], t_global0 + tt[max(m - 1, 0)], e.reason, mode,
                                stopped=e) from None
        # ---- look for the first event on the output grid
        k_ev, i_ev = None, None
        if any(tg in phase_modes(phase) for _, tg in model.events):
            n = len(grid)
            E = np.asarray(model.indicator.map(n)(res["x"].T, np.tile(p[:, None], (1, n)), grid[None, :]))
            for i, (kind, target) in enumerate(model.events):
                if target not in phase_modes(phase):
                    continue
                e = E[i].copy()
                if kind == "release":
                    if book.n_touch >= contact.max_contacts:
                        continue
                    e[tt < book.release_after] = 1.0
                elif target == book.released_from:
                    k_arm = _armed_from(e)
                    e[:k_arm] += REARM_GAP
                neg = np.nonzero(e[1:] < 0)[0]
                if neg.size and (k_ev is None or neg[0] + 1 < k_ev):
                    k_ev, i_ev = int(neg[0]) + 1, i
        if k_ev is None:
            segs.append(_Segment(mode, tt, ch, res["x"][-1], res["stats"], book.pending_loss))
            break
        # ---- refine, keep the samples before the event and the pre-event state
        k0 = k_ev - 1
        kind, target = model.events[i_ev]
        try:
            if kind == "release" and E[i_ev, k0] < 0:
                # the normal force went negative during the dwell after a touch-down: the
                # release is due when the dwell ends (no root to refine in the bracket)
                t_ev = min(max(book.release_after, tt[k0]), tt[k_ev])
                pe0 = with_interval(model, p, tt[k0], t_ev - tt[k0])
                x_ev = _advance(model, pe0, res["x"][k0], t_ev - tt[k0], sol)
            elif kind == "release" and tt[k0] < book.release_after < tt[k_ev]:
                # the dwell ends inside the bracket: the indicator counts from its end on
                t_d = book.release_after
                pd = with_interval(model, p, tt[k0], t_d - tt[k0])
                x_d = _advance(model, pd, res["x"][k0], t_d - tt[k0], sol)
                f_d = _indicator(model, i_ev, x_d, pd, 1.0)
                if f_d < 0:
                    t_ev, x_ev = t_d, x_d
                else:
                    t_ev, x_ev = _refine(model, i_ev, p, x_d, t_d, tt[k_ev], f_d, float(E[i_ev, k_ev]), sol,
                                         fallback=(x, t_cur))
            else:
                shift = 0.0
                if kind == "touchdown" and target == book.released_from and k_ev < _armed_from(E[i_ev]):
                    shift = REARM_GAP                   # not armed yet: a penetration beyond REARM_GAP
                t_ev, x_ev = _refine(model, i_ev, p, res["x"][k0], tt[k0], tt[k_ev], float(E[i_ev, k0]) + shift,
                                     float(E[i_ev, k_ev]) + shift, sol, fallback=(x, t_cur), shift=shift)
            W_ev = _work_to(model, p, res, k0, tt, t_ev, (x, t_cur), sol)
            pe = with_interval(model, p, tt[k0], t_ev - tt[k0])
        except RuntimeError as e:
            segs.append(_Segment(mode, tt[:k_ev], {n: ch[n][:k_ev] for n in ch}, res["x"][k0], res["stats"],
                                 book.pending_loss))
            raise _PhaseFailure(segs, t_global0 + tt[k0], t_global0 + tt[k_ev],
                                "locating the " + kind + " event: " + _idas_reason(str(e)), mode) from None
        ch_ev = channels(model, pe, np.array([1.0]), x_ev[None, :], W_ev[None, :])
        seg_ch = {n: np.concatenate([ch[n][:k_ev], ch_ev[n]]) for n in ch}
        segs.append(_Segment(mode, np.concatenate([tt[:k_ev], [t_ev]]), seg_ch, x_ev, res["stats"], book.pending_loss))
        # ---- the transition
        def touch_model(target=target, t_ev=t_ev):
            new = build_model(model_spec(scenario, phase, target))
            return new, pack_params(new, scenario, phase, theta0, T_end - t_ev, t_off=t_ev, yaw=yaw, slope=slope,
                                    plan=plan), 0.0

        try:
            x, mode = book.transition(kind, target, x_ev, t_ev, float(ch_ev["gap"][0]), touch_model, events, mode)
        except TransitionError as e:
            raise _PhaseFailure(segs, t_global0 + t_ev, t_global0 + t_ev, f"the {kind} map failed: {e}",
                                mode) from None
        t_cur = t_ev
    return segs, mode


@lru_cache(maxsize=256)
def _phase_setup(scenario: Scenario, phase: Phase, theta0: float, T_end: float, yaw: float, slope, plan):
    """The compiled models of a phase's modes, their parameter vectors and the output
    grid (cached: a batch or an optimizer repeats them; the arrays are read-only)."""
    cms = [_compiled(model_spec(scenario, phase, m)) for m in phase_modes(phase)]
    packed: dict = {}
    for cm in cms:              # the modes of a plane share their parameter names
        if cm.names not in packed:
            pk = pack_params(cm, scenario, phase, theta0, T_end, yaw=yaw, slope=slope, plan=plan)
            pk.flags.writeable = False
            packed[cm.names] = pk
    grid = output_grid(T_end, scenario.solver.output_dt)
    grid.flags.writeable = False
    return cms, [packed[cm.names] for cm in cms], grid


def _run_phase_compiled(scenario: Scenario, phase: Phase, theta0: float, T_end: float, x0: np.ndarray, mode: str,
                        events: list, t_global0: float, yaw: float = 0.0, slope: float | None = None,
                        plan: tuple[float, float] | None = None) -> tuple[list[_Segment], str]:
    """``_run_phase`` on the compiled engine (``solver.formulation = "compiled"``).

    One parameter vector per mode covers the whole phase (t_off = 0, T = the phase's
    duration). The whole loop over segments runs in C (``bxopt/csrc/hybrid.c``): each
    segment is one call of the mode's compiled integrator from the segment's start to the
    phase's end, which returns at the first event located on its dense output (the same
    indicators, dwell and Zeno rules as the DAE path), then its channels and the event's
    transition (flattening and plastic impact on the DAE model's mech, compiled). Python
    only unpacks the samples and writes the event records."""
    from .engine import EngineUnavailable, run_phase

    sol = scenario.solver
    modes = phase_modes(phase)
    cms, ps, grid = _phase_setup(scenario, phase, theta0, T_end, yaw, slope, plan)
    try:
        r = run_phase(cms, ps, modes.index(mode), x0, T_end, grid, sol.reltol, sol.abstol,
                      sol.max_steps, EVENT_T_TOL / T_end, phase.contact.max_contacts, phase.contact.min_dwell,
                      REARM_GAP, PROJECTION_TOL, PROJECTION_MAXIT)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None
    names = cms[0].channel_names
    S, Y = r["S"], r["Y"]
    segs: list[_Segment] = []
    ns = len(r["seg_mode"])
    for k in range(ns):
        a, b = int(r["seg_start"][k]), int(r["seg_start"][k + 1])
        Yk = Y[:, a:b]                                          # channels x samples (rows contiguous)
        stats = {"nsteps": int(r["seg_stats"][k, 0]), "netfails": int(r["seg_stats"][k, 1]),
                 "nfevals": int(r["seg_stats"][k, 2]), "nind": int(r["seg_stats"][k, 3]), "formulation": "compiled"}
        if k == ns - 1 and r["rc"] < 0:
            stats["error"] = r["message"]
        segs.append(_Segment(modes[int(r["seg_mode"][k])], T_end * S[a:b], dict(zip(names, Yk)), r["x_end"], stats,
                             float(r["seg_loss"][k]), Yk))
    for kind, to, s_ev, rec in zip(r["ev_kind"], r["ev_to"], r["ev_s"], r["ev_records"]):
        tg = t_global0 + T_end * float(s_ev)
        if kind == 2:
            events.append(_zeno_record(phase, tg, phase.contact.max_contacts))
        elif kind == 1:
            events.append(_release_record(phase, modes[int(to)], tg))
        else:
            events.append(_touchdown_record(cms[int(to)], rec["x_ev"], rec["x_flat"], rec["x_after"], rec["lam"],
                                            rec["pre"], rec["post"], phase, modes[int(to)], tg, rec["gap"]))
    if r["rc"] < 0:
        t_fail = t_global0 + T_end * r["s_fail"]
        raise _PhaseFailure(segs, t_fail, t_fail, "compiled Dormand-Prince: " + r["message"],
                            modes[int(r["seg_mode"][-1])],
                            Status.EVENT_LIMIT if r["rc"] == COMPILED_EVENT_LIMIT else Status.SOLVER_FAILURE)
    return segs, modes[r["mode_end"]]


@dataclass
class _Book:
    """The DAE loop's event bookkeeping (``bxopt/csrc/hybrid.c`` keeps the same for the
    compiled one): touch-downs so far, the release's dwell, the energy the last event
    removed (J), the mode the last release left (its touch-down waits for REARM_GAP)."""

    phase: Phase
    t_global0: float
    n_touch: int = 0
    release_after: float = 0.0
    pending_loss: float = 0.0
    released_from: str | None = None

    def transition(self, kind: str, target: str, x_ev: np.ndarray, t_ev: float, gap_ev: float,
                   touch_model: Callable, events: list, source: str | None = None) -> tuple[np.ndarray, str]:
        """Apply an event at phase-local t_ev from mode ``source``; returns the new state
        and mode. ``touch_model()`` gives (model of the new mode, its p, normalized time)."""
        self.released_from = source if kind == "release" else None
        contact = self.phase.contact
        tg = self.t_global0 + t_ev
        if kind == "touchdown":
            new, pn, s = touch_model()
            x, rec = _touchdown(new, pn, s, x_ev, self.phase, target, tg, gap_ev)
            events.append(rec)
            self.n_touch += 1
            self.pending_loss = rec["energy_removed_J"]
            self.release_after = t_ev + contact.min_dwell
            if self.n_touch >= contact.max_contacts:
                events.append(_zeno_record(self.phase, tg, self.n_touch))
            elif contact.min_dwell <= 0.0:
                # a normal force that pulls right after the impact: the body leaves at once
                # (no contact segment; csrc/hybrid.c does the same)
                rel = [(i, tg2) for i, (k, tg2) in enumerate(new.events) if k == "release"]
                if rel and _indicator(new, rel[0][0], x, pn, s) < 0:
                    events.append(_release_record(self.phase, rel[0][1], tg))
                    self.released_from = target
                    return x, rel[0][1]
            return x, target
        events.append(_release_record(self.phase, target, tg))
        self.pending_loss = 0.0
        return x_ev, target


def _touchdown(new, pn: np.ndarray, s: float, x_ev: np.ndarray, phase: Phase, target: str, t_global: float,
               gap_ev: float) -> tuple[np.ndarray, dict]:
    """Flatten onto the new mode's constraints and apply the plastic impact at state x_ev
    (normalized time s of ``pn``). Returns the post-impact state and the event record."""
    xf, xp, Lam, pre, post = flatten_and_impact(new, x_ev, pn, s)
    return xp, _touchdown_record(new, x_ev, xf, xp, Lam, pre, post, phase, target, t_global, gap_ev)


def _touchdown_record(new, x_ev, xf, xp, Lam, pre, post, phase: Phase, target: str, t_global: float,
                      gap_ev: float) -> dict:
    """The touch-down's event record from the states before, flattened and after (full
    DAE states), the impulses and (T, V) before and after."""
    contact = phase.contact
    (Tm, Vm), (Tp, Vp) = (float(pre[0]), float(pre[1])), (float(post[0]), float(post[1]))
    nq = new.nq
    ni, mi = new.normal_index, new.moment_index
    imp_n = float(Lam[ni]) if ni is not None else 0.0
    io = kin.PHIE_IDX if new.spec.plane == "XY" else IDX_BE     # the body orientation in q
    return {
        "kind": "touchdown", "phase": phase.name, "mode": target, "t": t_global,
        "gap_at_event_m": gap_ev,
        "centre_before_m": [float(x_ev[2]), float(x_ev[3])],
        "centre_after_m": [float(xp[2]), float(xp[3])],
        "flattening_rotation_rad": float(xf[io] - x_ev[io]),
        "centre_velocity_before_m_per_s": [float(x_ev[nq + 2]), float(x_ev[nq + 3])],
        "centre_velocity_after_m_per_s": [float(xp[nq + 2]), float(xp[nq + 3])],
        "impulse_normal_Ns": imp_n,
        "impulse_moment_Nms": float(Lam[mi]) if mi is not None else 0.0,
        "impulse_toe_Ns": [float(Lam[0]), float(Lam[1])],
        "impact_duration_s": contact.impact_duration,
        "avg_force_normal_N": imp_n / contact.impact_duration,
        "avg_force_toe_N": float(np.hypot(Lam[0], Lam[1])) / contact.impact_duration,
        "T_before_J": Tm, "T_after_J": Tp, "kinetic_energy_lost_J": Tm - Tp,
        "flattening_dV_J": Vp - Vm,
        "energy_removed_J": (Tm + Vm) - (Tp + Vp),
    }


def _zeno_record(phase: Phase, t_global: float, n_touch: int) -> dict:
    return {"kind": "zeno_guard", "phase": phase.name, "t": t_global,
            "note": f"{n_touch} touch-downs: release disabled for the rest of the phase"}


def _release_record(phase: Phase, target: str, t_global: float) -> dict:
    return {"kind": "release", "phase": phase.name, "mode": target, "t": t_global, "energy_removed_J": 0.0}


class _PhaseFailure(Exception):
    def __init__(self, segs, ta, tb, reason, mode, status: Status = Status.SOLVER_FAILURE,
                 stopped: _Stopped | None = None):
        super().__init__(reason)
        self.segs, self.ta, self.tb, self.reason, self.mode, self.status = segs, ta, tb, reason, mode, status
        self.stopped = stopped


def _segments_to_trajectory(segs: list[_Segment], phase: Phase, t_global0: float, w_off: np.ndarray,
                            e_off: float, stats: dict, sdict: dict, status: Status = Status.OK,
                            message: str = "ok") -> Trajectory:
    """Join a phase's segments: cumulative work, event losses and the energy residual."""
    names = list(segs[0].ch)
    mats = [sg.mat if sg.mat is not None else np.array([sg.ch[n] for n in names]) for sg in segs]
    lens = [m.shape[1] for m in mats]
    nc = len(names)
    M = np.empty((nc + 2, sum(lens)))                    # the channels, then W_events and E_res
    np.concatenate(mats, axis=1, out=M[:nc])
    Y = M[:nc]
    iw = [names.index("W_diss"), names.index("W_in")]
    offs = np.empty((2, len(segs)))
    w_ev = np.empty(len(segs))
    acc = np.asarray(w_off, dtype=float).copy()
    W_events = e_off
    for j, m in enumerate(mats):                         # each segment's works start at 0
        offs[:, j] = acc
        if j > 0:
            W_events += segs[j].loss_before
        w_ev[j] = W_events
        acc = acc + m[iw, -1]
    Y[iw] += np.repeat(offs, lens, axis=1)
    ch = dict(zip(names, Y))
    M[nc] = np.repeat(w_ev, lens)
    ch["W_events"] = M[nc]
    E = ch["T"] + ch["V"]
    M[nc + 1] = E - E[0] + (ch["W_diss"] - ch["W_diss"][0]) - (ch["W_in"] - ch["W_in"][0]) \
        + (ch["W_events"] - ch["W_events"][0])
    ch["E_res"] = M[nc + 1]
    t = t_global0 + np.concatenate([sg.t for sg in segs])
    info = PhaseInfo(phase.name, phase.kind, float(t[0]), float(t[-1]), stats)
    return Trajectory(t, np.full(len(t), phase.name), ch, dict(_UNITS), [info], status=status, message=message,
                      scenario=sdict, stacked=(names + ["W_events", "E_res"], M))   # concat stacks in one copy


@dataclass
class _Carry:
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


def _corotate(x: np.ndarray, dw: float) -> np.ndarray:
    """``bxopt.transitions.corotation``: a rigid rotation of rate dw (rad/s) about O added."""
    return np.asarray(transitions.corotation(x.size // 2)(x, dw)).ravel()


def _plan_start(model, x_side: np.ndarray, p: np.ndarray, yaw: float) -> np.ndarray:
    """``bxopt.transitions.plan_start`` (XY -> SF-2a) for the SF-2a model."""
    xi = np.asarray(model.init((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), p)).ravel()
    return np.asarray(transitions.plan_start(model.nq, x_side.size // 2)(xi, x_side, yaw)).ravel()


def _model_for(scenario: Scenario, phase: Phase, mode: str):
    """The model a phase runs in a mode: the DAE Model, or with ``solver.formulation =
    "compiled"`` (rigid or no contact) the compiled engine, whose mech/init are the DAE's."""
    spec = model_spec(scenario, phase, mode)
    if scenario.solver.formulation == "compiled" and phase.contact.model != "compliant":
        return _compiled(spec)
    return build_model(spec)


def compiled_specs(scenario: Scenario) -> list[ModelSpec]:
    """The specs whose compiled engines a scenario uses (every mode of every phase with
    rigid or no contact)."""
    return list(dict.fromkeys(model_spec(scenario, ph, m) for ph in scenario.phases
                              if ph.contact.model != "compliant" for m in phase_modes(ph)))


def _prepare_compiled(scenario: Scenario) -> None:
    """Build the scenario's missing engine libraries up front, in parallel (once per
    scenario structure and cache directory in a process)."""
    from .engine import EngineUnavailable, cache_dir, prepare

    specs = _specs_of(scenario)
    key = (specs, str(cache_dir()))
    if key in _PREPARED:
        return
    try:
        prepare(specs)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None
    _PREPARED.add(key)


#: (specs, cache directory) already prepared in this process.
_PREPARED: set = set()


@lru_cache(maxsize=256)
def _specs_of(scenario: Scenario) -> tuple[ModelSpec, ...]:
    return tuple(compiled_specs(scenario))


def _compiled(spec: ModelSpec):
    """The compiled engine of a spec; no compiler is an input error of the formulation."""
    from .engine import EngineUnavailable, compiled

    try:
        return compiled(spec)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None


def _model_and_params(scenario: Scenario, phase: Phase, mode: str, theta0: float, T: float, yaw: float,
                      slope: float, lengths) -> tuple:
    """A phase's model in a mode and its parameter vector (the compiled ones from the
    phase's cached set-up, which the phase's run uses too)."""
    if scenario.solver.formulation == "compiled" and phase.contact.model != "compliant":
        cms, ps, _ = _phase_setup(scenario, phase, theta0, T, yaw, slope, lengths)
        k = phase_modes(phase).index(mode)
        return cms[k], ps[k].copy()
    model = _model_for(scenario, phase, mode)
    return model, pack_params(model, scenario, phase, theta0, T, yaw=yaw, slope=slope, plan=lengths)


def _start_state(scenario, phase, idx, carry: _Carry, T, events, t_start):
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
    xz = phase.kind == "SF2a"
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
    if phase.initial == "rest":                # the resting posture (bxopt.posture)
        mode, phi = _rest_posture(scenario, phase, idx, theta0, T, carry, lengths)
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = np.asarray(model.init(phi, (0.0, 0.0, 0.0, 0.0), _at_rest(model, p, phase))).ravel()
        if not moving:
            return model, mode, x0, theta0, lengths
        note = "the resting posture with the pallet at rest, then " + note
    elif phase.initial is not None:
        mode = modes[0]
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = np.asarray(model.init(phase.initial.phi, phase.initial.dphi, _at_rest(model, p, phase))).ravel()
        if phase.initial.dq is not None:            # the velocities as printed (DAE path only)
            if xz or scenario.solver.formulation == "compiled":
                raise InputError(f"phase[{idx}].initial.dq", "printed velocities need a side-plane phase (F1, SF2b) "
                                 "on solver.formulation = \"dae\" (the compiled engine's joint angles cannot "
                                 "hold velocities off the constraints)")
            x0[model.nq:] = phase.initial.dq
        if not xz:
            _check_initial(phase, idx, x0)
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
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = _plan_start(model, carry.x, _at_rest(model, p, phase), carry.yaw)
        note = "XY -> SF-2a: side-plane chain projected on the horizontal, horizontal velocities kept, " + note
        full = (b.L[0] + b.L[1] + b.L[2]) * math.cos(carry.slope)
        if phase.pallet.L_t is None and abs(lengths[0]) < 0.25 * full:
            extra = {"warning": f"the projected leg L_t = {lengths[0] * 1e3:.1f} mm is short against its "
                                f"extended {full * 1e3:.0f} mm: the plan view's leg is nearly degenerate; "
                                "consider giving L_t and L_b in the SF2a phase"}
    elif not xz and carry.plane == "XZ":
        mode = carry.mode_side if carry.mode_side in modes else modes[0]
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        nqs = carry.x_side.size // 2
        x0 = _corotate(np.concatenate([carry.x_side[:nqs], np.zeros(nqs)]), 0.0 if moving else phase.omega)
        xp = carry.x
        extra = {"dropped_plan_swing": {"beta1_rad": float(xp[4]), "beta4_rad": float(xp[6]),
                                        "note": "SF-2a's plan-view swing is not carried into the side plane"}}
        note = ("SF-2a -> XY: last side-plane configuration, at rest relative to the pallet and carried by "
                "its rotation, " + note)
    else:
        mode = carry.mode if carry.mode in modes else modes[0]
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
        x0 = carry.x
        if not xz and not moving:
            x0 = _corotate(x0, phase.omega - carry.omega)
            note = "velocities relative to the pallet kept, its change of rate superposed as a rigid motion; " + note
    if moving:
        step = ("; its constant rate starts with a velocity step, applied as this plastic impact"
                if phase.motion.law == "constant-rate" else "")
        note = f"pallet at rest before the {phase.motion.law} motion law{step}; " + note
    if mode in ("slide", "wall_left", "wall_right"):
        x0 = project(model, x0, p, 0.0)
    T_before = float(model.mech(x0, _at_rest(model, p, phase) if moving else p, 0.0)[4])
    x0, Lam = impact(model, x0, p, 0.0)
    T_after = float(model.mech(x0, p, 0.0)[4])
    events.append({"kind": "phase_start", "phase": phase.name, "t": t_start,
                   "impulse_toe_Ns": [float(Lam[0]), float(Lam[1])],
                   "T_before_J": T_before, "T_after_J": T_after,
                   "energy_removed_J": T_before - T_after, "note": note, **extra})
    rel = [(i, tg) for i, (k, tg) in enumerate(model.events) if k == "release" and tg in modes]
    if rel and phase.contact.min_dwell <= 0.0 and _release_indicator(model, rel[0][0], x0, p) < 0:
        # continued in contact with a normal force that pulls: the body leaves at once
        mode = rel[0][1]
        events.append(_release_record(phase, mode, t_start))
        model, p = _model_and_params(scenario, phase, mode, theta0, T, carry.yaw, carry.slope, lengths)
    return model, mode, x0, theta0, lengths


def _rest_posture(scenario, phase, idx, theta0, T, carry, lengths):
    """(mode, the four init angles) of the phase's resting posture: static equilibrium on
    the pallet held at its start angle (``bxopt.posture``), the joints' rest angles as the
    guess."""
    from .posture import rest_posture

    modes = ["free", "slide"] if "slide" in phase_modes(phase) else ["free"]
    model, p = _model_and_params(scenario, phase, "free", theta0, T, carry.yaw, carry.slope, lengths)
    p = p.copy()
    p[model.index("omega")] = 0.0                      # the pallet held still
    j = scenario.joints
    guess = (phase.pallet.rest if phase.kind == "SF2a" else j.rest)
    specs = {m: model_spec(scenario, phase, m) for m in modes}
    post = rest_posture(specs, p, np.asarray(guess, dtype=float), phase.contact.model, f"phase[{idx}].initial")
    return post.mode, post.angles()


def _at_rest(model, p: np.ndarray, phase: Phase) -> np.ndarray:
    """p with the pallet at rest at the phase's start (the constant-rate motion law's
    omega = 0; the finite-acceleration laws start at rest by themselves)."""
    if phase.motion is None or phase.motion.law != "constant-rate":
        return p
    p = p.copy()
    p[model.index("omega")] = 0.0
    return p


def _run_stages(scenario: Scenario, phase: Phase, theta0: float, x0: np.ndarray, mode: str, events: list,
                t_global0: float, yaw: float, slope: float, plan) -> tuple[list[_Segment], str]:
    """A phase with a motion law (``bxopt.cycle``): the motion stage, the stop, the dwell
    stage, as one phase's segments (phase-local times). The stop maps the velocities by a
    plastic impact onto the dwell's constraints (the pallet at rest); where the body lies
    on the surface and that impact would pull it, onto the free chain's instead (a release
    at the stop)."""
    segs: list[_Segment] = []
    t_off, x, loss = 0.0, x0, 0.0
    prev = None
    for k, (st, T) in enumerate(stages(phase)):
        if k:
            try:
                x, mode, loss = _stop(scenario, prev, st, theta0, T, x, mode, events, t_global0 + t_off, yaw, slope,
                                      plan)
            except TransitionError as e:
                raise _PhaseFailure(segs, t_global0 + t_off, t_global0 + t_off, f"the motion's stop map failed: {e}",
                                    mode) from None
        try:
            part, mode = _run_phase(scenario, st, theta0, T, x, mode, events, t_global0 + t_off, yaw=yaw,
                                    slope=slope, plan=plan)
        except _PhaseFailure as f:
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


def _stop(scenario, prev, st, theta0, T, x, mode, events, t_global, yaw, slope, plan):
    """The motion's stop at the start of the dwell stage ``st`` after the stage ``prev`` =
    (phase, duration): (state, mode, energy removed J). The kinetic energy before is the
    moving stage's (T depends on the pallet's rate through the rods' velocities)."""
    m0, p0 = _model_and_params(scenario, prev[0], mode, theta0, prev[1], yaw, slope, plan)
    T_before = float(m0.mech(x, p0, 1.0)[4])
    model, p = _model_and_params(scenario, st, mode, theta0, T, yaw, slope, plan)
    xp, Lam = impact(model, x, p, 0.0)
    released = False
    if model.normal_index is not None and Lam[model.normal_index] < 0:
        mode, released = phase_modes(st)[0], True
        model, p = _model_and_params(scenario, st, mode, theta0, T, yaw, slope, plan)
        xp, Lam = impact(model, x, p, 0.0)
    T_after = float(model.mech(xp, p, 0.0)[4])
    events.append({"kind": "motion_stop", "phase": st.name, "t": t_global, "law": st.motion.law,
                   "impulse_toe_Ns": [float(Lam[0]), float(Lam[1])], "T_before_J": T_before, "T_after_J": T_after,
                   "energy_removed_J": T_before - T_after, "released": released,
                   "note": "the pallet stops: plastic map of the velocities onto the dwell's constraints"})
    return xp, mode, T_before - T_after


def _release_indicator(model, i: int, x: np.ndarray, p: np.ndarray) -> float:
    """Release indicator i (the normal force, N) at a full state at s = 0, for a DAE Model
    or a compiled CModel."""
    if hasattr(model, "from_full"):
        return float(model.indicators(model.from_full(x), p, 0.0)[i])
    return _indicator(model, i, x, p, 0.0)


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
    by the mappings of ``_start_state``; ``on_phase_start`` (if given) is called with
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
    token = _CONTROL.set(_Control(progress, scenario.solver.max_wall_s))
    acc: dict = {"parts": [], "events": [], "at": (scenario.phases[0].name, 0.0)}
    try:
        return _simulate(scenario, progress, acc, on_phase_start)
    except RunInterrupted:
        raise
    except KeyboardInterrupt:       # outside a phase's integration (between phases, progress)
        partial = concat(acc["parts"], events=acc["events"]) if acc["parts"] else None
        raise _stopped_error(*acc["at"], "interrupted (Ctrl-C)", True, partial) from None
    finally:
        _CONTROL.reset(token)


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
    from .config import scenario_to_dict

    sdict = scenario_to_dict(scenario)
    if scenario.solver.formulation == "compiled":
        _prepare_compiled(scenario)
    parts: list[Trajectory] = acc["parts"]       # shared with simulate(): kept on an interrupt
    events: list[dict] = acc["events"]
    carry = _Carry(slope=scenario.shackle.theta)
    t_start = 0.0
    w_off = np.zeros(2)
    e_off = 0.0
    for idx, phase in enumerate(scenario.phases):
        acc["at"] = (phase.name, t_start)
        xz = phase.kind == "SF2a"
        T = phase_duration(phase, carry.slope)
        n_ev0 = len(events)
        ctl = _CONTROL.get()
        try:
            if ctl is not None:
                ctl.check()
            try:
                model, mode, x0, theta0, lengths = _start_state(scenario, phase, idx, carry, T, events, t_start)
            except TransitionError as e:
                partial = concat(parts, events=events) if parts else None
                raise SolverError(phase.name, t_start, f"the start map failed: {e}", _SOLVER_HINT, partial) from None
            if on_phase_start is not None:
                on_phase_start(PhaseStart(idx, phase, mode, np.array(x0, dtype=float), T, theta0, carry.yaw,
                                          carry.slope, lengths, t_start))
            t0 = time.perf_counter()
            if phase.motion is not None:
                segs, mode_end = _run_stages(scenario, phase, theta0, x0, mode, events, t_start, carry.yaw,
                                             carry.slope, lengths)
            else:
                segs, mode_end = _run_phase(scenario, phase, theta0, T, x0, mode, events, t_start, yaw=carry.yaw,
                                            slope=carry.slope, plan=lengths)
        except (KeyboardInterrupt, _Stopped) as e:
            partial = concat(parts, events=events) if parts else None
            sig = isinstance(e, KeyboardInterrupt) or e.signal
            raise _stopped_error(phase.name, t_start, "interrupted (Ctrl-C)" if isinstance(e, KeyboardInterrupt)
                                 else e.reason, sig, partial) from None
        except _PhaseFailure as f:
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
        carry.omega = _end_rate(phase)
        if xz:
            carry.yaw = float(part["theta"][-1])
        else:
            carry.slope = float(part["theta"][-1])
            carry.x_side, carry.mode_side = segs[-1].x_end, mode_end
            carry.plan_lengths = (float(part["J1x"][-1] - part["J4x"][-1]), float(part["J4x"][-1] - part["J5x"][-1]))
    traj = concat(parts, events=events)
    head, units = _head_channels(traj, scenario)
    fc, fu = forces.channels(traj)          # the thesis's Fc1 beside the toe and body forces
    return replace(traj, channels={**traj.channels, **head, **fc}, units={**traj.units, **units, **fu})


def _end_rate(phase: Phase) -> float:
    """The pallet's rate at a phase's end, rad/s: omega, or 0 after a motion law's stop
    (a constant rate without a dwell ends moving)."""
    m = phase.motion
    if m is None:
        return phase.omega
    return m.travel / m.time if (m.law == "constant-rate" and not phase.dwell) else 0.0


def _head_channels(traj: Trajectory, scenario: Scenario) -> tuple[dict, dict]:
    """Head swing (§4.6.1, eq 4-2) driven by the body's orientation in plan: the pallet's
    turn in the XY phases, beta_e in SF-2a. The neck is attached at the body's front end,
    a from the centre on the side away from the hip; in plan the head sits at
    J5 - a u(beta_e) - l u(gamma), at the body centre's height."""
    from .head import response_recurrence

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
    g_u, _ = response_recurrence(h, bk, slope, neck.k / neck.J, neck.b / neck.J, float(bk[0]), float(slope[0]))
    gamma = np.interp(t, tk, g_u)
    # the hip lies along +u(beta) from the centre (J5 = J4 - L_b u(beta_e)), so the front
    # of the body, where the neck sits, is along u(beta + pi), and so is the neck at rest;
    # in plan (X, Z) the head is centre + a u(beta + pi) + l u(gamma + pi), at the centre's Y
    # (bxopt.head.head_position, here without its input checks)
    be, ga = beta + np.pi, gamma + np.pi
    a_b, l_n = scenario.bird.a, neck.l
    return (dict(head_beta=beta, head_gamma=gamma,
                 head_X=traj["J5X"] + a_b * np.cos(be) + l_n * np.cos(ga), head_Y=traj["J5Y"].copy(),
                 head_Z=traj["J5Z"] + a_b * np.sin(be) + l_n * np.sin(ga)),
            dict(head_beta="rad", head_gamma="rad", head_X="m", head_Y="m", head_Z="m"))


def _idas_reason(msg: str) -> str:
    return sundials_reason(msg, "IDAS")[0]
