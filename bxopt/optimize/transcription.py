"""The NLP of a problem along the mode sequences of the current design.

Decision variables: the design u in [0, 1] (d = lower + (upper - lower) u), every bird's
switching times tau (phase-local, s) and the epigraph variable s (N) of the peak.
Each bird's run is a ``bxopt.gradients.DifferentiableRun`` built at the current design:
one IDAS interval per mode segment with the switching times as its ends (shooting in the
segments, single shooting in the states: the state passes through the transition
Functions from one segment to the next). Constraints, by group (reported by name):

- ``events``: the touch-down's gap (mm) = 0, the release's normal force (N) = 0, or the
  dwell's end (ms) = 0, at each switching time;
- ``order``: switching times increasing within a phase and before its end;
- ``peak``: every sample's objective term <= s, and every counted impact's average force;
- ``guard_gap``, ``guard_N``: gap >= 0 in free-mode samples, N >= 0 in contact-mode
  samples (interior samples of each segment: the ends are the events themselves);
- ``guard_pull``: at a touch-down released at once, the contact's normal force right after
  the impact <= 0 (it pulls, so the release at once stays the sequence);
- ``cycle_time``: the simulated phases last at most 60 / birds_per_minute - other_time;
- ``joint_torque``: |tau_i| <= max_joint_torque (optional welfare limit);
- ``end_theta``: the last side-plane sample's shackle angle >= end_theta_min_deg.

With ``smooth = "lse"`` the objective is (1/beta) log sum exp(beta F_k) over the same
terms instead of s (no ``peak`` group); its gap to the true peak is reported. With
``objective.percentile`` (several birds) it is the birds' tail mean (CVaR) in Rockafellar
and Uryasev's epigraph: t + sum(v_b) / ((1 - alpha) n) with v_b >= 0 and every term of
bird b <= t + v_b (the ``peak`` group), which equals ``objectives.tail_mean`` of the
birds' peaks at the NLP's optimum over (t, v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..gradients import DifferentiableRun
from .objectives import objective, over_birds, tail_level
from .problem import Problem

#: Scales of the event residuals: a gap in mm, a dwell in ms (N as is).
GAP_SCALE = 1e3
TIME_SCALE = 1e3


def run_channels(problem: Problem) -> tuple[str, ...]:
    """The channels each bird's run must sample for the problem."""
    obj = objective(problem.objective)
    ch = list(obj.channels) + ["gap", "N", "theta"]
    if problem.max_joint_torque is not None:
        ch += ["tau1", "tau2", "tau3", "tau4"]
    return tuple(dict.fromkeys(ch))


@dataclass
class Transcription:
    nlp: dict
    x0: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    groups: list[tuple[str, slice]]
    n_design: int
    tau_slices: list[slice]
    s_index: int | None
    lower: np.ndarray
    upper: np.ndarray
    terms: ca.Function = field(repr=False, default=None)   # x -> every peak term (and impact)
    term_labels: list = field(default_factory=list)          # per term: (bird, sample index or "impact j")
    percentile: float | None = None

    def bird_peaks(self, terms: np.ndarray) -> np.ndarray:
        """Each bird's peak (its largest term), from ``terms(x)``."""
        return _bird_peaks(self.term_labels, terms)

    def peak(self, terms: np.ndarray) -> float:
        """The objective over the birds (the worst, or the tail mean), from ``terms(x)``."""
        return over_birds(self.bird_peaks(np.asarray(terms).ravel()), self.percentile)

    def design(self, x: np.ndarray) -> np.ndarray:
        u = np.asarray(x, dtype=float).ravel()[:self.n_design]
        return self.lower + (self.upper - self.lower) * u

    def taus(self, x: np.ndarray) -> list[np.ndarray]:
        x = np.asarray(x, dtype=float).ravel()
        return [x[s] for s in self.tau_slices]


def _bird_peaks(labels: list, terms: np.ndarray) -> np.ndarray:
    birds = np.array([b for b, _ in labels])
    terms = np.asarray(terms).ravel()
    return np.array([float(np.max(terms[birds == b])) for b in range(int(birds.max()) + 1)])


def _segment_rows(run: DifferentiableRun) -> np.ndarray:
    """Per sample: True if it is an interior sample of its segment."""
    inner = []
    for sg in run.segs:
        n = len(sg.s_grid)
        inner += [False] + [True] * (n - 2) + [False] if n >= 2 else [False]
    return np.array(inner, dtype=bool)


def transcribe(problem: Problem, runs: list[DifferentiableRun], d_start: np.ndarray,
               joint=None) -> Transcription:
    """The NLP at the runs' design (``d_start``, which they were built at). ``joint``: the
    runs as one ``bxopt.optimize.parallel.JointGraph`` (evaluated on several cores), else
    each run's graph in this process."""
    obj = objective(problem.objective)
    lower = np.array([v.lower for v in problem.variables])
    upper = np.array([v.upper for v in problem.variables])
    nd = lower.size
    u = ca.MX.sym("u", nd)
    d = ca.DM(lower) + ca.DM(upper - lower) * u
    taus = [ca.MX.sym(f"tau{b}", r.tau0.size) for b, r in enumerate(runs)]
    tail = problem.percentile is not None
    use_s = problem.smooth == "none" and not tail
    s = ca.MX.sym("s") if use_s else None
    t_var = ca.MX.sym("t") if tail else None
    v_var = ca.MX.sym("v", len(runs)) if tail else None
    gs: dict[str, list] = {k: [] for k in ("events", "order", "peak", "guard_gap", "guard_N", "guard_pull",
                                           "cycle_time", "joint_torque", "end_theta")}
    bounds: dict[str, tuple[float, float]] = {
        "events": (0.0, 0.0), "order": (0.0, math.inf), "peak": (-math.inf, 0.0), "guard_gap": (0.0, math.inf),
        "guard_N": (0.0, math.inf), "guard_pull": (-math.inf, 0.0), "cycle_time": (-math.inf, 0.0),
        "joint_torque": (-math.inf, 0.0), "end_theta": (0.0, math.inf)}
    all_terms = []
    labels: list = []
    if joint is not None:
        flat = joint(ca.vertcat(d, *taus))
        outs, o = [], 0
        for sizes in joint.sizes:
            parts = []
            for m in sizes:
                parts.append(flat[o:o + m])
                o += m
            outs.append(parts)
    for b, run in enumerate(runs):
        y, r, imp, _t, T, pull = outs[b] if joint is not None else run.graph(d, taus[b])
        n = run.n_samples
        ch = {c: y[i * n:(i + 1) * n] for i, c in enumerate(run.channels)}
        phases = run.scenario.phases
        # event residuals, scaled (a gap in mm, a dwell's end in ms, N as is)
        if run.tau0.size:
            sc = [{"gap": GAP_SCALE, "dwell": TIME_SCALE, "N": 1.0}[kd] for kd in run.residual_kinds]
            gs["events"].append(r * ca.DM(sc))
        # order of the switching times within each phase, and before the phase's end
        for k in range(len(phases)):
            idx = [i for i, e in enumerate(run.events) if e[0] == k]
            for a, c in zip(idx[:-1], idx[1:]):
                gs["order"].append(taus[b][c] - taus[b][a])
            if idx:
                gs["order"].append(T[k] - taus[b][idx[-1]])
        # peak terms
        sel = np.ones(n, dtype=bool)
        if problem.phases:
            sel = np.isin([phases[k].name for k in run.phase_of_sample], problem.phases)
        rows = np.flatnonzero(sel).tolist()
        terms = obj.terms({c: ch[c][rows] for c in obj.channels}, ca)
        labels += [(b, i) for _ in terms for i in rows]
        if obj.impact:
            keep = [i for i, k in enumerate(run.impacts) if not problem.phases or phases[k].name in problem.phases]
            if keep:
                terms.append(imp[keep])
                labels += [(b, f"impact {i}") for i in keep]
        tv = ca.vertcat(*terms)
        all_terms.append(tv)
        if use_s:
            gs["peak"].append(tv - s)
        elif tail:
            gs["peak"].append(tv - t_var - v_var[b])
        if problem.guards:
            inner = _segment_rows(run)
            contact = np.array([phases[k].contact.model == "rigid" for k in run.phase_of_sample])
            free = np.flatnonzero(inner & contact & (run.mode_of_sample == "free")).tolist()
            slide = np.flatnonzero(inner & (run.mode_of_sample == "slide")).tolist()
            if free:
                gs["guard_gap"].append(GAP_SCALE * ch["gap"][free])
            if slide:
                gs["guard_N"].append(ch["N"][slide])
            if pull.shape[0]:                   # an at-once release stays one: its contact pulls
                gs["guard_pull"].append(pull)
        if problem.max_joint_torque is not None:
            for c in ("tau1", "tau2", "tau3", "tau4"):
                gs["joint_torque"] += [ch[c] - problem.max_joint_torque, -ch[c] - problem.max_joint_torque]
        if problem.end_theta_min_deg is not None:
            xy = [i for i in range(n) if phases[run.phase_of_sample[i]].kind != "SF2a"]
            gs["end_theta"].append(ch["theta"][xy[-1]] - math.radians(problem.end_theta_min_deg))
        if b == 0 and problem.cycle_time is not None:
            gs["cycle_time"].append(ca.sum1(T) - problem.cycle_time)
    g_parts, lbg, ubg, groups = [], [], [], []
    off = 0
    for name, parts in gs.items():
        if not parts:
            continue
        e = ca.vertcat(*parts)
        m = e.shape[0]
        g_parts.append(e)
        lo, hi = bounds[name]
        lbg += [lo] * m
        ubg += [hi] * m
        groups.append((name, slice(off, off + m)))
        off += m
    allt = ca.vertcat(*all_terms)
    if use_s:
        f = s
    elif tail:
        f = t_var + ca.sum1(v_var) / ((1.0 - problem.percentile / 100.0) * len(runs))
    else:
        mx = ca.mmax(allt)
        f = mx + ca.log(ca.sum1(ca.exp(problem.beta * (allt - mx)))) / problem.beta
    x = ca.vertcat(u, *taus, *([s] if use_s else []), *([t_var, v_var] if tail else []))
    u0 = (np.asarray(d_start) - lower) / (upper - lower)
    tau0 = [r.tau0 for r in runs]
    xs = [u0] + tau0
    lbx = [np.zeros(nd)] + [np.zeros(t.size) for t in tau0]
    ubx = [np.ones(nd)] + [np.full(t.size, np.inf) for t in tau0]
    terms_fn = ca.Function("terms", [x], [allt])
    if use_s:
        x_tmp = np.concatenate(xs + [np.zeros(1)])
        s0 = float(np.max(np.asarray(terms_fn(x_tmp))))
        xs.append(np.array([s0]))
        lbx.append(np.array([0.0]))
        ubx.append(np.array([np.inf]))
    elif tail:                       # t at the tail mean's minimizer, v the excesses over it
        x_tmp = np.concatenate(xs + [np.zeros(1 + len(runs))])
        pk = _bird_peaks(labels, np.asarray(terms_fn(x_tmp)).ravel())
        t0 = tail_level(pk, problem.percentile)
        xs += [np.array([t0]), np.maximum(pk - t0, 0.0)]
        lbx += [np.array([0.0]), np.zeros(len(runs))]
        ubx += [np.array([np.inf]), np.full(len(runs), np.inf)]
    tau_slices, o = [], nd
    for t in tau0:
        tau_slices.append(slice(o, o + t.size))
        o += t.size
    return Transcription(nlp={"x": x, "f": f, "g": ca.vertcat(*g_parts)}, x0=np.concatenate(xs),
                         lbx=np.concatenate(lbx), ubx=np.concatenate(ubx), lbg=np.array(lbg), ubg=np.array(ubg),
                         groups=groups, n_design=nd, tau_slices=tau_slices, s_index=o if use_s else None,
                         lower=lower, upper=upper, terms=terms_fn, term_labels=labels,
                         percentile=problem.percentile)
