"""Objective registry: what "the peak" is, defined once for the NLP and for a trajectory.

Each entry gives the channels it reads and the per-sample terms whose maximum is the
objective: every term must stay below the epigraph variable s (so |F| <= s is the two
terms F and -F, a resultant is one term sqrt(Fx^2 + Fy^2)). The same function runs on
CasADi expressions (the NLP) and on numpy arrays (a re-simulation, the global stage),
``lib`` being ``casadi`` or ``numpy``. ``impact``: whether the touch-downs' average toe
forces (impulse / contact.impact_duration, N) count as terms too.

Over several birds the objective is the worst bird's peak, or (``percentile``) the mean of
the peaks above that percentile of the birds (``tail_mean``, CVaR): a percentile itself
jumps from one bird to another as the design moves and has no derivative there; the tail
mean is the smooth epigraph form (an upper bound of the percentile) that the NLP and the
global stage share, and the percentile is reported beside it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Objective:
    name: str
    channels: tuple[str, ...]
    terms: Callable[[dict, object], list]
    impact: bool
    unit: str
    doc: str


#: Added under a resultant's square root, N^2: its derivative is 0, not NaN, where the
#: force vanishes (the plan view's toe force is exactly 0 when a motion law starts from
#: rest); it moves a value by at most 1e-12 N.
RESULTANT_FLOOR = 1e-24


def _resultant(x: str, y: str):
    def f(ch, lib):
        return [lib.sqrt(ch[x] ** 2 + ch[y] ** 2 + RESULTANT_FLOOR)]
    return f


def _abs(*names: str):
    def f(ch, lib):
        out = []
        for n in names:
            out += [ch[n], -ch[n]]
        return out
    return f


OBJECTIVES: dict[str, Objective] = {o.name: o for o in (
    Objective("peak_toe_resultant", ("F_toe_x", "F_toe_y"), _resultant("F_toe_x", "F_toe_y"), True, "N",
              "peak shackle force on the toe, |F_toe| (the impacts' average force included)"),
    Objective("peak_toe_tangential", ("F_toe_t",), _abs("F_toe_t"), False, "N",
              "peak tangential toe force |F_toe_t| (along the shackle slot)"),
    Objective("peak_toe_normal", ("F_toe_n",), _abs("F_toe_n"), False, "N",
              "peak normal toe force |F_toe_n|"),
    Objective("peak_body", ("F_body_x", "F_body_y"), _resultant("F_body_x", "F_body_y"), False, "N",
              "peak force on the body through the hip"),
    Objective("peak_joint_torque", ("tau1", "tau2", "tau3", "tau4"), _abs("tau1", "tau2", "tau3", "tau4"), False,
              "N m", "peak joint torque over the four joints"),
)}


def objective(name: str) -> Objective:
    from ..errors import InputError

    if name not in OBJECTIVES:
        raise InputError("objective.kind", f"unknown {name!r}; allowed: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]


def trajectory_peak(obj: Objective, traj, phases: tuple[str, ...] | None = None) -> tuple[float, float]:
    """(the objective's value, its time in s) on a simulated Trajectory: the largest term
    over the samples of ``phases`` (default all) and, if counted, the impacts."""
    sel = np.ones(len(traj.t), dtype=bool) if not phases else np.isin(traj.phase, phases)
    ch = {c: np.asarray(traj[c])[sel] for c in obj.channels}
    T = np.vstack(obj.terms(ch, np))
    j = np.unravel_index(int(np.argmax(T)), T.shape)[1]
    best, t_best = float(np.max(T)), float(np.asarray(traj.t)[sel][j])
    if obj.impact:
        for e in traj.events:
            if e["kind"] == "touchdown" and (not phases or e["phase"] in phases) and e["avg_force_toe_N"] > best:
                best, t_best = float(e["avg_force_toe_N"]), float(e["t"])
    return best, t_best


# ---------------------------------------------------------------------------- over the birds
def tail_mean(peaks, percentile: float) -> float:
    """The mean of the birds' peaks above their ``percentile`` (CVaR, N): with alpha =
    percentile / 100 and n equally likely birds, min over t of t + sum(max(0, p_i - t)) /
    ((1 - alpha) n), attained at one of the p_i (Rockafellar and Uryasev's form, the one
    the NLP's epigraph uses). It bounds the percentile from above and is the worst
    bird once (1 - alpha) n <= 1."""
    return _tail(peaks, percentile)[0]


def tail_level(peaks, percentile: float) -> float:
    """The t of ``tail_mean``'s minimum (one of the peaks, at or above the percentile), N."""
    return _tail(peaks, percentile)[1]


def _tail(peaks, percentile: float) -> tuple[float, float]:
    p = np.asarray(peaks, dtype=float).ravel()
    w = 1.0 / ((1.0 - percentile / 100.0) * p.size)
    vals = [t + w * np.sum(np.maximum(p - t, 0.0)) for t in p]
    i = int(np.argmin(vals))
    return float(vals[i]), float(p[i])


def over_birds(peaks, percentile: float | None) -> float:
    """The objective over the birds' peaks: the worst bird (``percentile`` None), else
    ``tail_mean``."""
    return float(np.max(peaks)) if percentile is None else tail_mean(peaks, percentile)
