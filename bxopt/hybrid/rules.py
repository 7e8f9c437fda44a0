"""The hybrid rules, in one place: event tolerances, the re-arm rule, the dwell, the
Zeno guard, the release at once, and the event records.

Every backend applies these: the IDAS backend through ``Book`` between its integrator
calls, the compiled backend by handing the same numbers (``EVENT_T_TOL``,
``REARM_GAP``, ``contact.min_dwell``, ``contact.max_contacts``, the transition maps'
``PROJECTION_TOL``/``PROJECTION_MAXIT``) to ``csrc/hybrid.c``, which keeps the same
bookkeeping in C; ``tests/test_rearm.py`` and ``tests/test_engine.py`` check that both
give the same event lists.

* Touch-down: an indicator (a gap, m) crossing zero from above; the state is flattened
  onto the new mode's constraints and the velocities mapped by a plastic impact
  (``bxopt.hybrid.transitions``).
* Release: the normal force (a multiplier, N) crossing zero from above, counted only
  after ``contact.min_dwell`` s in contact. With min_dwell = 0 (the default) a
  touch-down whose normal force pulls right after the impact releases at once.
* Re-arm: after a release, the touch-down back into the mode just left is armed only once
  its gap has reached ``REARM_GAP`` at a sample point, and until then fires only on a
  penetration deeper than REARM_GAP.
* Zeno guard: after ``contact.max_contacts`` touch-downs in a phase, release is disabled
  for the rest of the phase (recorded).
* Events are located to ``EVENT_T_TOL`` s and kept on the bracket's non-negative side
  (a touch-down's gap >= 0, a release's N >= 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..model import kinematics as kin
from ..model.plan_view import IDX_BE
from . import transitions
from .transitions import flatten_and_impact

if TYPE_CHECKING:
    from ..params import Phase

__all__ = ["EVENT_MAX_ITER", "EVENT_T_TOL", "PROJECTION_MAXIT", "PROJECTION_TOL", "REARM_GAP", "Book",
           "armed_from", "indicator", "release_indicator", "release_record", "touchdown_record", "zeno_record"]

#: Event time tolerance, s (far below any output step), and the refinement's limit.
EVENT_T_TOL = 1e-10
EVENT_MAX_ITER = 60
#: Newton tolerance of the flattening projection and its iteration limit (bxopt.hybrid.transitions).
PROJECTION_TOL = transitions.PROJECTION_TOL
PROJECTION_MAXIT = transitions.PROJECTION_MAXIT
#: The release re-arm rule (both backends): after a release, the touch-down back into the
#: mode just left is armed only once its gap has reached REARM_GAP at a sample point (an
#: output point; the compiled engine also checks its step ends), and until then fires only
#: on a penetration deeper than REARM_GAP, m. Far above the located gap's error at a
#: release (~1e-10 m), far below the body's scale: a body released on the surface does not
#: touch down again at once, and a real re-contact is still caught.
REARM_GAP = 1e-7


def indicator(model, i: int, x: np.ndarray, p: np.ndarray, s: float) -> float:
    """Event indicator i of a DAE model's mode at one state (gap in m, or N in N)."""
    return float(np.asarray(model.indicator(x, p, s)).ravel()[i])


def release_indicator(model, i: int, x: np.ndarray, p: np.ndarray) -> float:
    """Release indicator i (the normal force, N) at a full state at s = 0, for a DAE Model
    or a compiled CModel."""
    if hasattr(model, "from_full"):
        return float(model.indicators(model.from_full(x), p, 0.0)[i])
    return indicator(model, i, x, p, 0.0)


def armed_from(gap: np.ndarray) -> int:
    """The first sample at which a touch-down indicator after a release is armed (its gap
    has reached REARM_GAP), or len(gap)."""
    k = np.nonzero(gap >= REARM_GAP)[0]
    return int(k[0]) if k.size else gap.size


@dataclass
class Book:
    """A phase's event bookkeeping (``bxopt/backends/csrc/hybrid.c`` keeps the same for the
    compiled backend): touch-downs so far, the release's dwell, the energy the last event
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
            xf, x, Lam, pre, post = flatten_and_impact(new, x_ev, pn, s)
            rec = touchdown_record(new, x_ev, xf, x, Lam, pre, post, self.phase, target, tg, gap_ev)
            events.append(rec)
            self.n_touch += 1
            self.pending_loss = rec["energy_removed_J"]
            self.release_after = t_ev + contact.min_dwell
            if self.n_touch >= contact.max_contacts:
                events.append(zeno_record(self.phase, tg, self.n_touch))
            elif contact.min_dwell <= 0.0:
                # a normal force that pulls right after the impact: the body leaves at once
                # (no contact segment; csrc/hybrid.c does the same)
                rel = [(i, tg2) for i, (k, tg2) in enumerate(new.events) if k == "release"]
                if rel and indicator(new, rel[0][0], x, pn, s) < 0:
                    events.append(release_record(self.phase, rel[0][1], tg))
                    self.released_from = target
                    return x, rel[0][1]
            return x, target
        events.append(release_record(self.phase, target, tg))
        self.pending_loss = 0.0
        return x_ev, target


def touchdown_record(new, x_ev, xf, xp, Lam, pre, post, phase: Phase, target: str, t_global: float,
                     gap_ev: float) -> dict:
    """The touch-down's event record from the states before, flattened and after (full
    DAE states), the impulses and (T, V) before and after."""
    contact = phase.contact
    (Tm, Vm), (Tp, Vp) = (float(pre[0]), float(pre[1])), (float(post[0]), float(post[1]))
    nq = new.nq
    ni, mi = new.normal_index, new.moment_index
    xe, xa, lam = (np.asarray(v, dtype=float).ravel().tolist() for v in (x_ev, xp, Lam))
    imp_n = lam[ni] if ni is not None else 0.0
    io = kin.PHIE_IDX if new.spec.plane == "XY" else IDX_BE     # the body orientation in q
    return {
        "kind": "touchdown", "phase": phase.name, "mode": target, "t": t_global,
        "gap_at_event_m": gap_ev,
        "centre_before_m": [xe[2], xe[3]],
        "centre_after_m": [xa[2], xa[3]],
        "flattening_rotation_rad": float(xf[io] - x_ev[io]),
        "centre_velocity_before_m_per_s": [xe[nq + 2], xe[nq + 3]],
        "centre_velocity_after_m_per_s": [xa[nq + 2], xa[nq + 3]],
        "impulse_normal_Ns": imp_n,
        "impulse_moment_Nms": lam[mi] if mi is not None else 0.0,
        "impulse_toe_Ns": [lam[0], lam[1]],
        "impact_duration_s": contact.impact_duration,
        "avg_force_normal_N": imp_n / contact.impact_duration,
        "avg_force_toe_N": float(np.hypot(lam[0], lam[1])) / contact.impact_duration,
        "T_before_J": Tm, "T_after_J": Tp, "kinetic_energy_lost_J": Tm - Tp,
        "flattening_dV_J": Vp - Vm,
        "energy_removed_J": (Tm + Vm) - (Tp + Vp),
    }


def zeno_record(phase: Phase, t_global: float, n_touch: int) -> dict:
    return {"kind": "zeno_guard", "phase": phase.name, "t": t_global,
            "note": f"{n_touch} touch-downs: release disabled for the rest of the phase"}


def release_record(phase: Phase, target: str, t_global: float) -> dict:
    return {"kind": "release", "phase": phase.name, "mode": target, "t": t_global, "energy_removed_J": 0.0}
