"""The NLP of a problem along the mode sequences of the current design.

Decision variables: the design u in [0, 1] (d = lower + (upper - lower) u), every bird's
switching times tau (phase-local, s) and the epigraph variable s of the peak (N); with
``scaled`` (the SQP's NLP) tau is held in ms and s in units of the start's largest term, as
is the objective (``Transcription.f_scale``, ``tau_unit``), so a unit step weighs alike in
every variable, which the limited-memory Hessian's identity start assumes.
Each bird's run is a ``bxopt.gradients.DifferentiableRun`` built at the current design:
one IDAS interval per mode segment with the switching times as its ends (shooting in the
segments, single shooting in the states: the state passes through the transition
Functions from one segment to the next). Constraints, by group (reported by name):

- ``events``: the touch-down's gap (mm) = 0, the release's normal force (N) = 0, or the
  dwell's end (ms) = 0, at each switching time;
- ``order``: switching times increasing within a phase and before its end;
- ``peak``: every sample's objective term <= s, and every counted impact's average force;
- ``guard_gap``, ``guard_N``: gap >= 0 in free-mode samples (>= -REARM_GAP after a
  release until the simulator's rule arms the touch-down, ``_gap_floor``), N >= 0 in
  contact-mode samples (interior samples of each segment: the ends are the events themselves);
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
from ..hybrid.rules import REARM_GAP, armed_from
from .objectives import objective, over_birds, tail_level
from .problem import Problem

#: Scales of the event residuals: a gap in mm, a dwell in ms (N as is).
GAP_SCALE = 1e3
TIME_SCALE = 1e3
#: The switching times' unit in the NLP's variables, s (ms).
TAU_UNIT = 1e-3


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
    f_scale: float = 1.0            # the objective's (and s's, t's, v's) unit in the NLP, N
    tau_unit: float = 1.0           # the switching times' unit in the NLP, s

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
        """Each bird's switching times, s (the NLP holds them in ms)."""
        x = np.asarray(x, dtype=float).ravel()
        return [self.tau_unit * x[s] for s in self.tau_slices]

    def objective_value(self, f: float) -> float:
        """The NLP's objective value in the objective's unit (the NLP holds it scaled)."""
        return float(f) * self.f_scale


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


def _gap_floor(run: DifferentiableRun) -> np.ndarray:
    """Per sample, the gap (m) the simulator's touch-down rule allows (``bxopt.hybrid.rules``):
    after a release the indicator is armed only once the gap has reached REARM_GAP at a
    sample point, and until then a touch-down fires only on a penetration deeper than
    REARM_GAP, so those free samples are guarded by gap >= -REARM_GAP; 0 elsewhere. Where
    the arming falls is taken from the run's graph at its design and event times (the
    NLP's start; not ``evaluate``, whose Newton on the event times costs ~1 s a bird on
    the machine cycle)."""
    n = run.n_samples
    floor = np.zeros(n)
    gap = None                                  # the run's samples, evaluated only after a release
    o, armed, prev = 0, True, None
    for sg in run.segs:
        m = len(sg.s_grid)
        if prev is None or sg.phase != prev.phase:
            armed = True                        # a phase's start: its touch-down is armed
        elif sg.mode == "free" and prev.mode != "free":
            armed = False                       # a release (an event or at a stop)
        if sg.mode == "free" and not armed:
            if gap is None:
                y = np.asarray(run.graph(run.d0, run.tau0)[0]).ravel()     # the samples the NLP starts at
                gap = y[run.channels.index("gap") * n:][:n]
            k = armed_from(gap[o:o + m])
            floor[o:o + k] = -REARM_GAP
            armed = k < m
        o += m
        prev = sg
    return floor


def transcribe(problem: Problem, runs: list[DifferentiableRun], d_start: np.ndarray,
               joint=None, scaled: bool = True) -> Transcription:
    """The NLP at the runs' design (``d_start``, which they were built at). ``joint``: the
    runs as one ``bxopt.optimize.parallel.JointGraph`` (evaluated on several cores), else
    each run's graph in this process. ``scaled``: switching times in ms and the peak's
    variables in units of the start's largest term (module doc); False: s and N as they are
    (the NLP solver's registry entry says which it was measured with)."""
    obj = objective(problem.objective)
    lower = np.array([v.lower for v in problem.variables])
    upper = np.array([v.upper for v in problem.variables])
    nd = lower.size
    u = ca.MX.sym("u", nd)
    d = ca.DM(lower) + ca.DM(upper - lower) * u
    # the switching times are decision variables in ms (TAU_UNIT): a step in them then weighs
    # like a step in u or in the scaled peak, which L-BFGS's first (identity) Hessian assumes
    tau_n = [ca.MX.sym(f"tau{b}", r.tau0.size) for b, r in enumerate(runs)]
    tau_unit = TAU_UNIT if scaled else 1.0
    taus = [tau_unit * t for t in tau_n]
    tail = problem.percentile is not None
    use_s = problem.smooth == "none" and not tail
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
        all_terms.append(ca.vertcat(*terms))
        if problem.guards:
            inner = _segment_rows(run)
            contact = np.array([phases[k].contact.model == "rigid" for k in run.phase_of_sample])
            free = np.flatnonzero(inner & contact & (run.mode_of_sample == "free")).tolist()
            slide = np.flatnonzero(inner & (run.mode_of_sample == "slide")).tolist()
            if free:
                floor = _gap_floor(run)[free]
                gs["guard_gap"].append(GAP_SCALE * (ch["gap"][free] - ca.DM(floor)))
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
    allt = ca.vertcat(*all_terms)
    u0 = (np.asarray(d_start) - lower) / (upper - lower)
    tau0 = [r.tau0 / tau_unit for r in runs]
    xs = [u0] + tau0
    lbx = [np.zeros(nd)] + [np.zeros(t.size) for t in tau0]
    ubx = [np.ones(nd)] + [np.full(t.size, np.inf) for t in tau0]
    terms0 = np.asarray(ca.Function("terms0", [u, *tau_n], [allt])(u0, *tau0)).ravel()
    # the peak's variables (s, or the tail's t and v) and the objective in units of the
    # start's largest term, so the objective is ~1 and its gradient ~1 in them
    scale = max(float(np.max(np.abs(terms0))), 1e-9) if scaled else 1.0
    if use_s:
        s_n = ca.MX.sym("s")
        gs["peak"] = [tv - scale * s_n for tv in all_terms]
        f = s_n
        extra, xs_extra = [s_n], [np.array([np.max(terms0) / scale])]
        lb_extra, ub_extra = [np.array([0.0])], [np.array([np.inf])]
    elif tail:                       # t at the tail mean's minimizer, v the excesses over it
        t_n, v_n = ca.MX.sym("t"), ca.MX.sym("v", len(runs))
        gs["peak"] = [tv - scale * (t_n + v_n[b]) for b, tv in enumerate(all_terms)]
        f = t_n + ca.sum1(v_n) / ((1.0 - problem.percentile / 100.0) * len(runs))
        pk = _bird_peaks(labels, terms0)
        t0 = tail_level(pk, problem.percentile)
        extra, xs_extra = [t_n, v_n], [np.array([t0]) / scale, np.maximum(pk - t0, 0.0) / scale]
        lb_extra, ub_extra = [np.array([0.0]), np.zeros(len(runs))], [np.array([np.inf]), np.full(len(runs), np.inf)]
    else:
        mx = ca.mmax(allt)
        f = (mx + ca.log(ca.sum1(ca.exp(problem.beta * (allt - mx)))) / problem.beta) / scale
        extra, xs_extra, lb_extra, ub_extra = [], [], [], []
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
    x = ca.vertcat(u, *tau_n, *extra)
    xs += xs_extra
    lbx += lb_extra
    ubx += ub_extra
    terms_fn = ca.Function("terms", [x], [allt])
    tau_slices, o = [], nd
    for t in tau0:
        tau_slices.append(slice(o, o + t.size))
        o += t.size
    return Transcription(nlp={"x": x, "f": f, "g": ca.vertcat(*g_parts)}, x0=np.concatenate(xs),
                         lbx=np.concatenate(lbx), ubx=np.concatenate(ubx), lbg=np.array(lbg), ubg=np.array(ubg),
                         groups=groups, n_design=nd, tau_slices=tau_slices, s_index=o if use_s else None,
                         lower=lower, upper=upper, terms=terms_fn, term_labels=labels,
                         percentile=problem.percentile, f_scale=scale, tau_unit=tau_unit)
