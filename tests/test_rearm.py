"""The release re-arm rule (issue 12, defect 5): after a release the touch-down back is
armed only once the gap has opened (``bxopt.hybrid.rules.REARM_GAP``), on both backends.

Checked: the issue's reproduction case (a body released on the surface at 0.049 s used to
touch down again at once, 20 times, then be held by the Zeno guard with a pulling normal
force of -6 to -20 N on the DAE path; the compiled engine gave 4 events) gives the same
event list on both backends and never pulls; and no shipped or test scenario with contact
has a pulling normal force (N >= -1e-9 N: the event states sit on the bracket's
non-negative end, so what is left is round-off of the KKT solve) on either backend (the shipped
files the compiled engine runs are checked in tests/test_engine.py's
test_every_scenario_file_agrees, on the same runs as its agreement check).
"""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest
from problems import ROOT, chain_mapped, f1_rigid, lift_and_land, sf2a, slide_conservative

import bxopt
from bxopt import load_scenario
from bxopt.config import scenario_from_dict

#: The normal force a sample may show without counting as a pull, N (round-off of the
#: contact multiplier's KKT solve at ~10 N forces; a pull of the defect was -6 N).
N_TOL = 1e-9
#: Event times of the two backends agree to their state error over the indicator's rate
#: (the same bound as tests/test_engine.py's shipped-scenario check).
T_TOL = 1e-6


def _both(sc):
    """The DAE and compiled runs; a start with printed (constraint-breaking) velocities
    runs on the DAE path only (the compiled engine refuses it as an input error)."""
    forms = ("dae",) if any(p.initial is not None and not isinstance(p.initial, str) and p.initial.dq is not None
                            for p in sc.phases) else \
        ("dae", "compiled")
    return [bxopt.simulate(replace(sc, solver=replace(sc.solver, formulation=f))) for f in forms]


def _events(tr):
    return [(e["kind"], e["phase"], e["t"]) for e in tr.events if e["kind"] in ("touchdown", "release", "zeno_guard")]


def _same_events(a, b):
    ea, eb = _events(a), _events(b)
    assert [e[:2] for e in ea] == [e[:2] for e in eb]
    assert all(abs(x[2] - y[2]) < T_TOL for x, y in zip(ea, eb))


def released_on_the_surface():
    """The issue's case: sf2b_contact_table4-2.toml with the rest angles at the start and
    the joint rates that put the body at rest relative to the ground."""
    d = tomllib.loads((ROOT / "studies" / "scenarios" / "sf2b_contact_table4-2.toml").read_text())
    d["joints"]["rest_deg"] = [88.8, 69.4, 116.0, 99.0]
    d["phase"][0]["initial"]["dphi"] = [-6.2964, -12.585, -10.0578, 4.9608]
    return scenario_from_dict(d)


def test_release_on_the_surface_does_not_touch_down_again():
    """The issue's case on both backends: one touch-down, one release, then free."""
    dae, comp = _both(released_on_the_surface())
    _same_events(dae, comp)
    kinds = [e[0] for e in _events(dae)]
    assert kinds == ["touchdown", "release"]          # released once, stays free (it used to chatter)
    t_rel = _events(dae)[1][2]
    assert 0.045 < t_rel < 0.055
    for tr in (dae, comp):
        assert np.min(tr["N"]) >= -N_TOL
        after = tr.t > t_rel + 1e-3
        assert np.all(tr["N"][after] == 0.0)           # free: no contact force at all
        assert np.max(tr["gap"][after]) > 1e-3         # and the body clears the shackle


def _cases():
    # the shipped files: those the engine can run are checked in tests/test_engine.py's
    # test_every_scenario_file_agrees (the same runs); here the DAE-only ones
    files = {p.stem: p for p in sorted((ROOT / "studies" / "scenarios").glob("*.toml"))
             if any(ph.initial is not None and not isinstance(ph.initial, str) and ph.initial.dq is not None
                    for ph in load_scenario(p).phases)}
    out = [pytest.param(lambda p=p: load_scenario(p), id=k) for k, p in files.items()]
    out += [pytest.param(f, id=f.__name__) for f in (f1_rigid, lift_and_land, slide_conservative, chain_mapped,
                                                      released_on_the_surface)]
    out.append(pytest.param(lambda: sf2a(gravity=True, walls=(0.07, 0.07), contact="rigid", dphi=(3.0, 0.0, 0.0, 0.0)),
                            id="sf2a_walls"))
    return out


@pytest.mark.parametrize("make", _cases())
def test_no_pulling_normal_force_and_the_same_events(make):
    runs = _both(make())
    if len(runs) == 2:
        _same_events(*runs)
    for tr in runs:
        assert np.all(tr["N"] >= -N_TOL)             # NaN fails too
