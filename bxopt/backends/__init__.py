"""Backends: the ways a phase is integrated, from a registry (``Solver.formulation``).

* "dae": the constrained Lagrange DAE on IDAS (``bxopt.backends.idas``), every phase;
* "joint-ode": the free side-plane chain as the joint-angle ODE on CVODES, the rest on IDAS;
* "compiled": each mode's joint-angle ODE as generated C with our Dormand-Prince driver and
  the whole hybrid phase loop in C (``bxopt.backends.compiled``); rigid or no contact.

Each implements ``bxopt.backends.base.Backend``; ``backend_for`` picks a phase's (a phase
the formulation's backend does not support runs on "dae"). Every backend applies the one
set of hybrid rules (``bxopt.hybrid.rules``) and transition maps
(``bxopt.hybrid.transitions``); ``tests/test_engine.py`` checks the compiled backend
against the DAE one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import Backend
from .compiled import CompiledBackend
from .idas import IdasBackend

if TYPE_CHECKING:
    from ..params import Phase, Scenario

__all__ = ["BACKENDS", "Backend", "backend_for", "register_backend"]

#: The registry: ``Solver.formulation`` -> its backend.
BACKENDS: dict[str, Backend] = {
    "dae": IdasBackend(),
    "joint-ode": IdasBackend(name="joint-ode", ode=True),
    "compiled": CompiledBackend(),
}


def register_backend(backend: Backend) -> Backend:
    """Add (or replace) a backend under ``backend.name``; returns it."""
    BACKENDS[backend.name] = backend
    return backend


def backend_for(scenario: Scenario, phase: Phase) -> Backend:
    """The backend that runs ``phase`` of ``scenario``: its formulation's, else "dae"."""
    be = BACKENDS[scenario.solver.formulation]
    return be if be.supports(phase) else BACKENDS["dae"]
