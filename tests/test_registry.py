"""Variants are registry entries (issue 10): a new phase kind is one ``register_phase_kind``
call plus its model code, a new backend one ``register_backend`` call; nothing else in
the package changes. Toy entries, removed after each test."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
from problems import f1

import bxopt
from bxopt.backends import BACKENDS, IdasBackend, register_backend
from bxopt.errors import InputError
from bxopt.hybrid.phases import PHASE_KINDS, SIDE_MODES, PhaseKind, register_phase_kind
from bxopt.model.side import ModelSpec


@pytest.fixture
def toy_kind():
    """"HOLD": the fixed shackle of F-1 without the finger, lasting half its stated
    duration (its own duration rule), on linear joints whatever the scenario says (its
    own model spec)."""
    kind = register_phase_kind(PhaseKind(
        "HOLD", "XY", lambda sc, ph, mode, law: ModelSpec(joint_law="linear", mode=mode, **law),
        SIDE_MODES, lambda ph, theta0: 0.5 * ph.duration, "toy: the shackle held, no finger"))
    yield kind
    PHASE_KINDS.pop("HOLD")


def test_a_phase_kind_is_one_registry_entry(toy_kind):
    base = f1()
    ph = base.phases[0]
    hold = replace(base, phases=(replace(ph, kind="HOLD", name="HOLD", duration=0.2,
                                         finger=replace(ph.finger, profile="none")),))
    ref = replace(base, phases=(replace(ph, duration=0.1, finger=replace(ph.finger, profile="none")),))
    a, b = bxopt.simulate(hold), bxopt.simulate(ref)
    assert a.ok and b.ok
    assert a.t[-1] == pytest.approx(0.1, abs=1e-12)           # the entry's duration rule
    assert a.phases[0].kind == "HOLD"
    # the same model and start as an F-1 phase without finger: the same run to round-off
    for ch in ("phi1", "phi3", "F_toe_x", "E_res"):
        assert np.max(np.abs(a[ch] - b[ch])) < 1e-12


def test_an_unregistered_kind_is_an_input_error():
    ph = f1().phases[0]
    with pytest.raises(InputError, match="phase.kind"):
        replace(ph, kind="HOLD")


@dataclass(frozen=True, eq=False)
class _Counting(IdasBackend):
    name: str = "counting"
    calls: list = None  # type: ignore[assignment]

    def run_phase(self, *a, **k):
        self.calls.append(a[1].name)
        return super().run_phase(*a, **k)


def test_a_backend_is_one_registry_entry():
    be = register_backend(_Counting(calls=[]))
    try:
        s = f1()
        r = bxopt.simulate(replace(s, solver=replace(s.solver, formulation="counting")))
        d = bxopt.simulate(s)
        assert be.calls == [p.name for p in s.phases]
        assert np.array_equal(r["phi1"], d["phi1"])
    finally:
        BACKENDS.pop("counting")
    with pytest.raises(InputError, match="solver.formulation"):
        replace(s.solver, formulation="counting")
