"""Phase kinds, from a registry: each kind's model spec, modes, duration and plane.

A phase kind (``Phase.kind``) says which model a phase runs and how long: the thesis's
three functions are entries of ``PHASE_KINDS`` (F-1 the finger load on the fixed
shackle, SF-2a the pallet's turn about the vertical axis in the plan view, SF-2b the
pallet's tip to vertical in the side plane). A new kind is one ``register_phase_kind``
call plus its model code (``tests/test_registry.py`` adds a toy one); the phase loop
(``bxopt.simulate``), the start maps (``bxopt.hybrid.start``), the backends and the
design API read the entry, never the kind's name.

Contact models (``Phase.contact.model``) map to the modes a phase can be in through the
kind's ``modes`` table (the side plane's rigid contact: free and slide; the plan view's:
free and one mode per sidewall).

The parameter vector p of a phase's model is declared once in
``bxopt.hybrid.param_vector``; ``pack_params`` orders its values by the model's names.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..model.lagrange import Model
from ..model.side import ModelSpec
from .cycle import motion_spec
from .param_vector import param_vector

if TYPE_CHECKING:
    from ..params import Phase, Scenario

__all__ = ["PHASE_KINDS", "PhaseKind", "kind_of", "model_spec", "output_grid", "pack_params", "phase_duration",
           "phase_modes", "register_phase_kind", "with_interval"]


@dataclass(frozen=True)
class PhaseKind:
    """One phase kind: its plane ("XY" side plane, "XZ" plan view), the ModelSpec of a
    phase in a mode (``spec(scenario, phase, mode, law)``, law: the motion law's spec
    fields), the modes of each contact model, its simulated duration
    (``duration(phase, theta0)``, s) and a one-line description."""

    name: str
    plane: str
    spec: Callable[..., ModelSpec]
    modes: Mapping[str, tuple[str, ...]]
    duration: Callable[..., float]
    doc: str = ""


#: The registry (``Phase.kind`` -> its entry).
PHASE_KINDS: dict[str, PhaseKind] = {}


def register_phase_kind(kind: PhaseKind) -> PhaseKind:
    """Add (or replace) a phase kind; returns it."""
    if kind.plane not in ("XY", "XZ"):
        raise ValueError(f"a phase kind's plane is 'XY' or 'XZ', got {kind.plane!r}")
    PHASE_KINDS[kind.name] = kind
    return kind


def kind_of(phase: Phase) -> PhaseKind:
    """The registry entry of a phase's kind."""
    try:
        return PHASE_KINDS[phase.kind]
    except KeyError:
        raise InputError("phase.kind", f"must be one of {list(PHASE_KINDS)}, got {phase.kind!r}") from None


def _side_spec(scenario: Scenario, phase: Phase, mode: str, law: dict) -> ModelSpec:
    """The side-plane model (``bxopt.model.side``) with the scenario's joint law and the
    phase's finger profile."""
    f = phase.finger
    if f.profile == "table":
        return ModelSpec(joint_law=scenario.joints.law, finger="table", n_table=len(f.times), mode=mode, **law)
    if f.profile == "raised-cosine":
        return ModelSpec(joint_law=scenario.joints.law, finger=f.profile, mode=mode, **law)
    return ModelSpec(joint_law=scenario.joints.law, mode=mode, **law)


def _plan_spec(scenario: Scenario, phase: Phase, mode: str, law: dict) -> ModelSpec:
    """The plan-view model (``bxopt.model.plan_view``): linear joints (assumption 6 keeps
    the hock and knee still; the hip's plan-view springs are linear)."""
    return ModelSpec(joint_law="linear", mode=mode, plane="XZ", **law)


def _own_duration(phase: Phase, theta0: float) -> float:
    return phase.duration


def _to_vertical(phase: Phase, theta0: float) -> float:
    """SF-2b stops at vertical (theta = 90 deg) if that comes first."""
    if theta0 >= math.pi / 2:
        raise InputError("phase.kind", f"SF2b needs the shackle below vertical at its start, it is at "
                                       f"{math.degrees(theta0):.3g} deg")
    return min(phase.duration, (math.pi / 2 - theta0) / phase.omega)


SIDE_MODES = {"none": ("free",), "rigid": ("free", "slide"), "compliant": ("compliant",)}
PLAN_MODES = {"none": ("free",), "rigid": ("free", "wall_left", "wall_right")}

register_phase_kind(PhaseKind("F1", "XY", _side_spec, SIDE_MODES, _own_duration,
                              "finger load on the fixed inclined shackle"))
register_phase_kind(PhaseKind("SF2a", "XZ", _plan_spec, PLAN_MODES, _own_duration,
                              "pallet turns about the vertical axis (plan view, sidewalls)"))
register_phase_kind(PhaseKind("SF2b", "XY", _side_spec, SIDE_MODES, _to_vertical,
                              "pallet tips the shackle to vertical"))


def model_spec(scenario: Scenario, phase: Phase, mode: str = "free") -> ModelSpec:
    """The structural spec a phase needs in a given mode."""
    spec = kind_of(phase).spec
    try:
        return _model_spec(scenario, phase, mode, spec)
    except TypeError:                   # an unhashable scenario (not one of bxopt's own)
        return spec(scenario, phase, mode, motion_spec(phase))


@lru_cache(maxsize=256)
def _model_spec(scenario: Scenario, phase: Phase, mode: str, spec: Callable[..., ModelSpec]) -> ModelSpec:
    """``model_spec`` cached (a run asks for each phase's specs several times; keyed by the
    kind's spec function too, so a re-registered kind is not served a stale spec)."""
    return spec(scenario, phase, mode, motion_spec(phase))


def phase_modes(phase: Phase) -> tuple[str, ...]:
    """The modes a phase can be in, by its contact model."""
    modes = kind_of(phase).modes
    if phase.contact.model not in modes:
        raise InputError("phase.contact", f"a {phase.kind} phase takes contact {list(modes)}, got "
                                          f"{phase.contact.model!r}")
    return modes[phase.contact.model]


def phase_duration(phase: Phase, theta0: float) -> float:
    """Simulated duration, s: the kind's (SF2b stops at vertical if that comes first); a
    phase with a motion law lasts its motion time and dwell."""
    if phase.motion is not None:
        return phase.duration
    return kind_of(phase).duration(phase, theta0)


def pack_params(model: Model, scenario: Scenario, phase: Phase, theta0: float, T: float,
                t_off: float = 0.0, yaw: float = 0.0, slope: float | None = None,
                plan: tuple[float, float] | None = None) -> np.ndarray:
    """The parameter vector p of ``model`` for one phase (SI units); the integrator covers
    phase-local times t_off .. t_off + T. theta0 is the phase's initial shackle slope
    (XY) or pallet turn (SF-2a), rad; yaw the pallet's turn about the vertical axis
    during an XY phase (after an SF-2a), rad. The entries and their values are declared
    once in ``bxopt.hybrid.param_vector.PARAMS`` (the motion laws' by ``bxopt.hybrid.cycle``)."""
    return param_vector(model.spec, model.names, scenario, phase, theta0, T, t_off=t_off, yaw=yaw, slope=slope,
                        plan=plan)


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
