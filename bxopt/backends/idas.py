"""The IDAS backend: the constrained Lagrange DAE integrated by IDAS, events located by
our own root refinement (formulations "dae" and "joint-ode").

Events are located by our own root refinement on IDAS re-integrations, not by CasADi's
event support (see docs/model.md: CasADi's transition maps cannot change the constraint
set, fire on one crossing direction only, and need indicators free of z, while the
release indicator N is a multiplier). A sign change of the indicator between two output
points is bracketed and refined by the Illinois method, each trial integrating from the
left output point with the same built integrator (time offset and length are
parameters). The hybrid rules (dwell, re-arm, Zeno guard, release at once) are
``bxopt.hybrid.rules``'.

With ``solver.formulation = "joint-ode"`` a side-plane phase (F1, SF2b) with contact
"none" is integrated by the joint-angle ODE of ``bxopt.model.joint_ode`` (CVODES) and its
channels computed by mapping to the DAE's full state; contact phases (rigid, compliant)
and SF-2a keep the DAE (IDAS).
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import InputError, TransitionError, sundials_reason
from ..hybrid.phases import model_spec, output_grid, pack_params, phase_modes, with_interval
from ..hybrid.rules import EVENT_MAX_ITER, EVENT_T_TOL, REARM_GAP, Book, armed_from, indicator
from ..model import joint_ode
from ..model.channels import CHANNELS
from ..model.lagrange import Model
from ..model.side import build_model
from . import dae_library
from .base import CONTROL, PhaseFailure, Segment, Stopped
from .compiled import EngineUnavailable

__all__ = ["CHUNK_SAMPLES", "IdasBackend", "channels", "idas_reason", "integrate", "quiet_stderr"]

#: Output samples per integrator call in a long phase (DAE and joint-ode paths): between
#: the calls a run reports progress, checks solver.max_wall_s and can be stopped (Ctrl-C)
#: keeping what it computed. Shorter phases are integrated in one call.
CHUNK_SAMPLES = 2000


def dae_model(scenario, phase, mode: str) -> Model:
    """The phase's DAE model in ``mode``; with solver.compiled_dae the same model whose
    ``dae`` is its compiled library (``bxopt.backends.dae_library``)."""
    model = build_model(model_spec(scenario, phase, mode))
    if not scenario.solver.compiled_dae:
        return model
    with _no_compiler_refused():
        return dae_library.with_library(model)


@contextmanager
def _no_compiler_refused():
    """A library that cannot be built (no C compiler, an unwritable cache) as the input
    error of solver.compiled_dae."""
    try:
        yield
    except EngineUnavailable as e:
        raise InputError("solver.compiled_dae", f"{e}; set it to false to integrate without the library") from None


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
        with quiet_stderr():   # SUNDIALS prints its failure; the retry below handles it
            r = F(x0=x0, z0=z0, p=p)
    except RuntimeError:
        F = model.integrator(tuple(grid), reltol, abstol, max_steps, jit, calc_ic=not calc_ic)
        with quiet_stderr():   # its failure is raised as RuntimeError with the reason
            r = F(x0=x0, z0=z0, p=p)
    wall = time.perf_counter() - t0
    X = np.hstack([x0[:, None], np.asarray(r["xf"])])
    W = np.hstack([np.zeros((2, 1)), np.asarray(r["qf"])])
    st = F.stats()
    stats = {"wall_s": wall, "nsteps": int(st.get("nsteps", 0)), "nfevals": int(st.get("nfevals", 0)),
             "nlinsetups": int(st.get("nlinsetups", 0)), "netfails": int(st.get("netfails", 0))}
    return {"x": X.T, "W": W.T, "stats": stats}


@contextmanager
def quiet_streams(*streams):
    """Silence the C-level file descriptors of ``streams`` (default stdout and stderr: the
    solvers' own lines, CasADi's dump of a failing call's inputs) for a call whose failure is
    reported otherwise; a stream without a real descriptor (e.g. captured) is left alone."""
    saved = []
    null = _devnull()
    try:
        for stream in streams or (sys.stdout, sys.stderr):
            try:
                fd = stream.fileno()
            except (AttributeError, OSError, ValueError):
                continue
            stream.flush()
            saved.append((fd, os.dup(fd)))
            os.dup2(null, fd)
        yield
    finally:
        for fd, dup in saved:
            os.dup2(dup, fd)
            os.close(dup)


@lru_cache(maxsize=1)
def _devnull() -> int:
    """A descriptor of the null device, opened once per process (a sweep quiets every case)."""
    return os.open(os.devnull, os.O_WRONLY)


@contextmanager
def quiet_stderr():
    """Silence the C-level stderr (SUNDIALS's own messages) for a call that has a fallback."""
    with quiet_streams(sys.stderr):
        yield


def integrate_partial(integ, model, p, x0, grid, reltol, abstol, max_steps, n_seg=16):
    """After a failure: integrate segment by segment with ``integ`` (``integrate`` or
    ``joint_ode.integrate``) to keep what succeeds. Returns (the result up to the last good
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


class _ChunkFailed(Exception):
    def __init__(self, res: dict, sa: float, sb: float, error: RuntimeError) -> None:
        super().__init__(str(error))
        self.res, self.sa, self.sb, self.error = res, sa, sb, error


def integrate_watched(integ, model, p, x0, grid, sol, label: str, t0: float, T: float) -> dict:
    """``integ`` over ``grid``; a long grid (> CHUNK_SAMPLES) in chunks with progress lines,
    the wall-clock limit and Ctrl-C checked between them (Stopped with what was done; a
    chunk's failure is _ChunkFailed with the partial result)."""
    n = len(grid)
    if n <= CHUNK_SAMPLES + 1:
        return integ(model, p, x0, grid, sol.reltol, sol.abstol, sol.max_steps, sol.jit)
    ctl = CONTROL.get()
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
            raise Stopped("interrupted (Ctrl-C)", True, done(), float(grid[a])) from None
        except Stopped as e:
            e.res, e.s_end = done(), float(grid[a])
            raise
        except RuntimeError as e:
            part, sa, sb = integrate_partial(integ, model, p, x, grid[a:b + 1], sol.reltol, sol.abstol,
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
        ctl, parts = CONTROL.get(), []
        for a in range(0, n, CHUNK_SAMPLES):
            try:
                if ctl is not None:
                    ctl.check()
                parts.append(channels(model, p, grid[a:a + CHUNK_SAMPLES], x[a:a + CHUNK_SAMPLES],
                                      W[a:a + CHUNK_SAMPLES]))
            except (KeyboardInterrupt, Stopped) as ex:
                e = ex if isinstance(ex, Stopped) else Stopped("interrupted (Ctrl-C)", True)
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
        fc = indicator(model, i, xc, pc, 1.0) + shift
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


def run_phase(scenario, phase, theta0: float, T_end: float, x0: np.ndarray, mode: str, events: list,
              t_global0: float, yaw: float = 0.0, slope: float | None = None,
              plan: tuple[float, float] | None = None, ode: bool = False) -> tuple[list[Segment], str]:
    """Integrate one phase on IDAS, switching modes at events. Returns the segments and
    end mode. ``ode``: the free side-plane chain by the joint-angle ODE (CVODES)."""
    sol = scenario.solver
    out_t = T_end * output_grid(T_end, sol.output_dt)
    segs: list[Segment] = []
    t_cur, x = 0.0, x0
    book = Book(phase, t_global0)
    contact = phase.contact
    while True:
        model = dae_model(scenario, phase, mode)
        later = out_t[out_t > t_cur + 1e-12]
        if later.size == 0:
            break
        Tseg = T_end - t_cur
        grid = np.concatenate([[0.0], (later - t_cur) / Tseg])
        grid[-1] = 1.0
        p = pack_params(model, scenario, phase, theta0, Tseg, t_off=t_cur, yaw=yaw, slope=slope, plan=plan)
        # ---- the joint-ode formulation (bxopt.model.joint_ode): the free side-plane chain
        #      as an ODE in the joint angles (CVODES); the same states, W and channels come back
        if ode and contact.model == "none" and joint_ode.supports(model.spec):
            integ = joint_ode.integrate
            if len(grid) <= CHUNK_SAMPLES + 1:      # build errors: not IDAS's
                joint_ode.build_joint_ode(model.spec).integrator(tuple(grid), sol.reltol, sol.abstol,
                                                                 sol.max_steps, sol.jit)
        else:
            integ = integrate
            if len(grid) <= CHUNK_SAMPLES + 1:      # build errors: not IDAS's
                model.integrator(tuple(grid), sol.reltol, sol.abstol, sol.max_steps, sol.jit)
        # ---- end of the joint-ode branch
        try:
            res = integrate_watched(integ, model, p, x, grid, sol, f"phase {phase.name}", t_global0 + t_cur, Tseg)
        except Stopped as e:
            res = e.res
            n = res["x"].shape[0]
            ch = channels(model, p, grid[:n], res["x"], res["W"])
            segs.append(Segment(mode, t_cur + Tseg * grid[:n], ch, res["x"][-1], {"error": e.reason},
                                 book.pending_loss))
            t_stop = t_global0 + t_cur + Tseg * e.s_end
            raise PhaseFailure(segs, t_stop, t_stop, e.reason, mode, stopped=e) from None
        except (RuntimeError, _ChunkFailed) as e:
            if isinstance(e, _ChunkFailed):
                res, sa, sb, e = e.res, e.sa, e.sb, e.error
            else:
                res, sa, sb = integrate_partial(integ, model, p, x, grid, sol.reltol, sol.abstol, sol.max_steps)
            n = res["x"].shape[0]
            ch = channels(model, p, grid[:n], res["x"], res["W"])
            segs.append(Segment(mode, t_cur + Tseg * grid[:n], ch, res["x"][-1], {"error": str(e)}, book.pending_loss))
            raise PhaseFailure(segs, t_global0 + t_cur + Tseg * sa, t_global0 + t_cur + Tseg * sb,
                                idas_reason(str(e)), mode) from None
        tt = t_cur + Tseg * grid
        try:
            ch = channels(model, p, grid, res["x"], res["W"])
        except Stopped as e:
            m = len(next(iter(e.ch.values()))) if e.ch else 0
            if m:
                segs.append(Segment(mode, tt[:m], e.ch, res["x"][m - 1], {"error": e.reason}, book.pending_loss))
            raise PhaseFailure(segs, t_global0 + tt[max(m - 1, 0)], t_global0 + tt[max(m - 1, 0)], e.reason, mode,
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
                    k_arm = armed_from(e)
                    e[:k_arm] += REARM_GAP
                neg = np.nonzero(e[1:] < 0)[0]
                if neg.size and (k_ev is None or neg[0] + 1 < k_ev):
                    k_ev, i_ev = int(neg[0]) + 1, i
        if k_ev is None:
            segs.append(Segment(mode, tt, ch, res["x"][-1], res["stats"], book.pending_loss))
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
                f_d = indicator(model, i_ev, x_d, pd, 1.0)
                if f_d < 0:
                    t_ev, x_ev = t_d, x_d
                else:
                    t_ev, x_ev = _refine(model, i_ev, p, x_d, t_d, tt[k_ev], f_d, float(E[i_ev, k_ev]), sol,
                                         fallback=(x, t_cur))
            else:
                shift = 0.0
                if kind == "touchdown" and target == book.released_from and k_ev < armed_from(E[i_ev]):
                    shift = REARM_GAP                   # not armed yet: a penetration beyond REARM_GAP
                t_ev, x_ev = _refine(model, i_ev, p, res["x"][k0], tt[k0], tt[k_ev], float(E[i_ev, k0]) + shift,
                                     float(E[i_ev, k_ev]) + shift, sol, fallback=(x, t_cur), shift=shift)
            W_ev = _work_to(model, p, res, k0, tt, t_ev, (x, t_cur), sol)
            pe = with_interval(model, p, tt[k0], t_ev - tt[k0])
        except RuntimeError as e:
            segs.append(Segment(mode, tt[:k_ev], {n: ch[n][:k_ev] for n in ch}, res["x"][k0], res["stats"],
                                 book.pending_loss))
            raise PhaseFailure(segs, t_global0 + tt[k0], t_global0 + tt[k_ev],
                                "locating the " + kind + " event: " + idas_reason(str(e)), mode) from None
        ch_ev = channels(model, pe, np.array([1.0]), x_ev[None, :], W_ev[None, :])
        seg_ch = {n: np.concatenate([ch[n][:k_ev], ch_ev[n]]) for n in ch}
        segs.append(Segment(mode, np.concatenate([tt[:k_ev], [t_ev]]), seg_ch, x_ev, res["stats"], book.pending_loss))
        # ---- the transition
        def touch_model(target=target, t_ev=t_ev):
            new = dae_model(scenario, phase, target)
            return new, pack_params(new, scenario, phase, theta0, T_end - t_ev, t_off=t_ev, yaw=yaw, slope=slope,
                                    plan=plan), 0.0

        try:
            x, mode = book.transition(kind, target, x_ev, t_ev, float(ch_ev["gap"][0]), touch_model, events, mode)
        except TransitionError as e:
            raise PhaseFailure(segs, t_global0 + t_ev, t_global0 + t_ev, f"the {kind} map failed: {e}",
                                mode) from None
        t_cur = t_ev
    return segs, mode


def idas_reason(msg: str) -> str:
    """One line of a SUNDIALS IDAS failure message."""
    return sundials_reason(msg, "IDAS")[0]


@dataclass(frozen=True)
class IdasBackend:
    """The DAE on IDAS (``ode``: the free side-plane chain by the joint-angle ODE on
    CVODES, the rest on IDAS)."""

    name: str = "dae"
    ode: bool = False

    def supports(self, phase) -> bool:
        return True

    def prepare(self, scenario, phases) -> None:
        """With solver.compiled_dae: the DAE libraries of the phases' modes, built in
        parallel where missing."""
        if scenario.solver.compiled_dae:
            with _no_compiler_refused():
                dae_library.prepare([build_model(model_spec(scenario, ph, m)).dae for ph in phases
                                     for m in phase_modes(ph)])

    def model_and_params(self, scenario, phase, mode: str, theta0: float, T: float, yaw: float, slope: float,
                         plan) -> tuple:
        model = dae_model(scenario, phase, mode)
        return model, pack_params(model, scenario, phase, theta0, T, yaw=yaw, slope=slope, plan=plan)

    def run_phase(self, scenario, phase, theta0: float, T_end: float, x0: np.ndarray, mode: str, events: list,
                  t_global0: float, yaw: float = 0.0, slope: float | None = None,
                  plan: tuple[float, float] | None = None) -> tuple[list[Segment], str]:
        return run_phase(scenario, phase, theta0, T_end, x0, mode, events, t_global0, yaw, slope, plan, self.ode)
