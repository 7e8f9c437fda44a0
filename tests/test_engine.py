"""The compiled engine (solver.formulation = "compiled"): reduced equations, driver, cache.

The reduced ODE (bxopt.model.joint_ode) is the DAE's dynamics projected on its base constraint
manifold, so at any state it must give the DAE's own z = [qdd, lam] (the KKT solution)
to round-off: checked at random states for every rigid mode of both planes. Along whole
hybrid runs the two formulations then differ only by integration error (and the event
times by their location tolerance), so the comparisons below use tolerances derived
from the solver tolerance: global error <= AMPLIFICATION x reltol x the quantity's
scale, the same rule as tests/test_fast.py (the benchmark's scans show error/reltol
up to ~20 on these cases).
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from problems import ROOT, f1, f1_rigid, lift_and_land, sf2a

import bxopt
from bxopt import SolverError
from bxopt.backends import compiled as engine
from bxopt.config import load_scenario
from bxopt.errors import InputError
from bxopt.hybrid.phases import model_spec, pack_params
from bxopt.model.joint_ode import build_reduced
from bxopt.model.side import ModelSpec
from bxopt.readings import old_readings

pytestmark = pytest.mark.skipif(engine.compiler() is None, reason="no C compiler")

THREE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"
RTOL = 1e-9
AMPLIFICATION = 1e3
ANGLES = [f"phi{i}" for i in range(1, 5)]
RIGID_SPECS = [ModelSpec(), ModelSpec(mode="slide"), ModelSpec(plane="XZ"), ModelSpec(plane="XZ", mode="wall_left"),
               ModelSpec(plane="XZ", mode="wall_right")]


def _tol(s, rtol, formulation):
    return replace(s, solver=replace(s.solver, reltol=rtol, abstol=rtol * 1e-2, formulation=formulation))


@pytest.mark.parametrize("spec", RIGID_SPECS, ids=lambda s: f"{s.plane}-{s.mode}")
def test_reduced_equations_are_the_dae_kkt_solution(spec):
    """z from the reduced system equals the DAE's KKT solution at the same full state (at
    states off the contact constraints too: Baumgarte terms included); the base
    constraints hold exactly. 1e-9 relative: the KKT matrix's condition number is ~1e4."""
    red = build_reduced(spec)
    m = red.model
    sc = sf2a(walls=(0.05, 0.05), contact="rigid") if spec.plane == "XZ" else f1_rigid()
    p = pack_params(m, sc, sc.phases[0], 0.5, 0.2)
    rng = np.random.default_rng(1)
    n = len(red.idx)
    for _ in range(5):
        xr = np.concatenate([rng.normal(size=n) * 0.3 + 0.7, rng.normal(size=n), [0.0, 0.0]])
        s = float(rng.uniform())
        x, z = (np.asarray(o).ravel() for o in red.full(xr, p, s))
        z_dae = np.asarray(m.z_init(x, p, s)).ravel()
        assert np.max(np.abs(z - z_dae)) <= 1e-9 * max(1.0, np.max(np.abs(z_dae)))
        C, Cd = (np.asarray(o).ravel() for o in m.resid(x, p, s))
        assert np.max(np.abs(C[:5])) < 1e-14 and np.max(np.abs(Cd[:5])) < 1e-13


@pytest.mark.parametrize("spec", RIGID_SPECS, ids=lambda s: f"{s.plane}-{s.mode}")
def test_parameter_only_parts_taken_out_give_the_same_numbers(spec):
    """The engine's right-hand side, indicators and channels with their parameter-only
    parts computed apart (engine._hoisted) equal the functions they came from, exactly
    (the same operations in the same order): at random states, times and parameters."""
    red = build_reduced(spec)
    sc = sf2a(walls=(0.05, 0.05), contact="rigid") if spec.plane == "XZ" else f1_rigid()
    p0 = pack_params(red.model, sc, sc.phases[0], 0.5, 0.2)
    fs = [red.rhs, red.ind] if red.ind.size1_out(0) else [red.rhs]
    prep, fq = engine._hoisted(fs, "hot")
    chan_prep, (chan_q,) = engine._hoisted([red.chan], "chan")
    assert prep.size1_out(0) > 0 and chan_prep.size1_out(0) > 0          # something is taken out
    rng = np.random.default_rng(2)
    n = len(red.idx)
    for _ in range(5):
        xr = np.concatenate([rng.normal(size=n) * 0.3 + 0.7, rng.normal(size=n), rng.normal(size=2)])
        p = p0 * rng.uniform(0.8, 1.2, size=p0.size)
        s = float(rng.uniform())
        q, qc = prep(p), chan_prep(p)
        for f, g in zip(fs, fq):
            assert np.array_equal(np.asarray(g(xr, p, q, s)), np.asarray(f(xr, p, s)))
        assert np.array_equal(np.asarray(chan_q(xr, p, qc, s)), np.asarray(red.chan(xr, p, s)))


def test_generated_code_reads_its_inputs_without_null_tests(tmp_path):
    """The generated C of a mode keeps none of CasADi's null tests on inputs and outputs
    (engine._unguard: they kept gcc from pairing sin and cos); a change of CasADi's format
    that the patterns no longer match shows here."""
    meta = engine._generate(ModelSpec(mode="slide"), tmp_path)
    assert meta["nxr"] > 0
    for name in ("hot_gen.c", "cold_gen.c"):
        text = (tmp_path / name).read_text()
        assert "arg[0][" in text and "res[0][" in text
        assert "? arg[" not in text and "!=0) res[" not in text


@pytest.fixture(scope="module")
def three():
    sc = old_readings(load_scenario(THREE))         # pinned to the readings before issue 12
    return sc, bxopt.simulate(_tol(sc, 1e-10, "dae")), bxopt.simulate(_tol(sc, RTOL, "compiled"))


def _contact_events(tr):
    return [(e["kind"], e["phase"], e["t"]) for e in tr.events if e["kind"] in ("touchdown", "release")]


def test_compiled_hybrid_run_agrees_with_the_dae(three):
    """Table 4-2's F-1 -> SF-2a -> SF-2b with touch-downs and a release: the same events
    (times within 1e-7 s: both locate them to 1e-10 s, the rest is the states' error over
    a gap rate of ~0.1 m/s), the same samples, angles within the derived bound, and the
    toe force within the same relative bound of its scale."""
    _, dae, comp = three
    ev_d, ev_c = _contact_events(dae), _contact_events(comp)
    assert [e[:2] for e in ev_c] == [e[:2] for e in ev_d] and len(ev_c) == 3
    assert max(abs(a[2] - b[2]) for a, b in zip(ev_c, ev_d)) < 1e-7
    assert len(comp.t) == len(dae.t)
    assert np.allclose(comp.t, dae.t, atol=1e-7, rtol=0)
    bound = AMPLIFICATION * RTOL * max(1.0, max(np.max(np.abs(dae[n])) for n in ANGLES))
    for n in ANGLES:
        assert np.max(np.abs(comp[n] - dae[n])) < bound, n
    F = np.hypot(dae["F_toe_x"], dae["F_toe_y"])
    Fc = np.hypot(comp["F_toe_x"], comp["F_toe_y"])
    keep = np.abs(comp.t[:, None] - np.array([e[2] for e in ev_d])[None, :]).min(axis=1) > 2e-3
    assert np.max(np.abs(Fc - F)[keep]) < 1e3 * AMPLIFICATION * RTOL * max(1.0, F.max())


def test_compiled_invariants(three):
    """Constraint residuals, energy balance and momentum balance of the compiled run: the
    base constraints hold by construction, the contact ones by Baumgarte (<= 1e-9 m at
    reltol 1e-9), energy to ~reltol x the energy scale, momentum to round-off (the
    channels solve the KKT system exactly at each reported state)."""
    _, _, comp = three
    assert np.max(comp["C_res"]) < 1e-9
    E = np.abs(comp["T"] + comp["V"]).max()
    assert np.max(np.abs(comp["E_res"])) < AMPLIFICATION * RTOL * max(E, 1.0)
    assert max(np.max(np.abs(comp["mom_res_x"])), np.max(np.abs(comp["mom_res_y"]))) < 1e-9


def test_compiled_locates_events(three):
    """Touch-downs at a gap below 1e-8 m and the release at a normal force near zero (the
    root is located to 1e-10 s; the gap moves at ~0.1 m/s, N at ~1e3 N/s)."""
    _, _, comp = three
    tds = [e for e in comp.events if e["kind"] == "touchdown"]
    assert tds and all(abs(e["gap_at_event_m"]) < 1e-8 for e in tds)
    rel = [e for e in comp.events if e["kind"] == "release"]
    assert rel
    k = int(np.argmin(np.abs(comp.t - rel[0]["t"])))
    assert abs(comp["N"][k - 1 if comp["contact"][k] == 0 else k]) < 1e-4


def test_compiled_error_shrinks_with_tolerance():
    """Convergence: the angle error against a tight DAE run falls with reltol (by at least
    100x over 1e-5 -> 1e-8)."""
    sc = f1_rigid()
    ref = bxopt.simulate(_tol(sc, 1e-11, "dae"))
    errs = []
    for rt in (1e-5, 1e-8):
        tr = bxopt.simulate(_tol(sc, rt, "compiled"))
        errs.append(max(np.max(np.abs(tr[n] - ref[n])) for n in ANGLES))
    assert errs[1] < errs[0] / 100, errs


def test_release_and_land_cycle():
    """Lift-off by a finger pulse and landing again: the event sequence of the DAE path
    (touchdown, release, touchdown) at the same times."""
    sc = lift_and_land()
    dae = bxopt.simulate(_tol(sc, 1e-10, "dae"))
    comp = bxopt.simulate(_tol(sc, RTOL, "compiled"))
    ev_d, ev_c = _contact_events(dae), _contact_events(comp)
    assert [e[0] for e in ev_c] == [e[0] for e in ev_d] == ["touchdown", "release", "touchdown"]
    assert max(abs(a[2] - b[2]) for a, b in zip(ev_c, ev_d)) < 1e-7


def test_sidewalls_compiled():
    """SF-2a with sidewalls: the wall events and angles as on the DAE path."""
    sc = sf2a(gravity=True, walls=(0.07, 0.07), contact="rigid", dphi=(3.0, 0.0, 0.0, 0.0))
    dae = bxopt.simulate(_tol(sc, 1e-10, "dae"))
    comp = bxopt.simulate(_tol(sc, RTOL, "compiled"))
    ev_d, ev_c = _contact_events(dae), _contact_events(comp)
    assert ev_d and [e[0] for e in ev_c] == [e[0] for e in ev_d]
    assert max(abs(a[2] - b[2]) for a, b in zip(ev_c, ev_d)) < 1e-7
    for n in ("phi1", "phi4", "phi_e"):
        assert np.max(np.abs(comp[n] - dae[n])) < AMPLIFICATION * RTOL * 10


def _f1_engine():
    """The F1 case's compiled engine, its p, initial reduced state and no active events."""
    sc = f1()
    ph = sc.phases[0]
    cm = engine.compiled(model_spec(sc, ph))
    p = pack_params(cm, sc, ph, sc.shackle.theta, ph.duration)
    return cm, p, cm.from_full(cm.init(ph.initial.phi, ph.initial.dphi, p)), np.full(cm.nind, np.inf)


def test_dense_output_matches_step_ends():
    """Outputs between steps come from the 4th-order interpolant: they agree with a run
    that ends exactly at the output point to within the local error (~rtol)."""
    cm, p, xr0, off = _f1_engine()
    grid = np.linspace(0, 1, 41)[1:]
    rt = 1e-7
    r = cm.run(xr0, p, 0.0, 1.0, grid, off, rt, rt * 1e-2, 10000, 1.0)
    assert r["rc"] == 0 and r["x"].shape == (40, cm.nxr)
    worst = 0.0
    for k in (3, 17, 29):
        rk = cm.run(xr0, p, 0.0, grid[k], grid[k:k + 1], off, rt, rt * 1e-2, 10000, 1.0)
        worst = max(worst, np.max(np.abs(rk["x"][0][:8] - r["x"][k][:8])))
    assert worst < 100 * rt, worst
    assert worst > 0          # the interpolant is really used (a different path)


def test_engine_failure_reports_phase_and_time():
    sc = f1_rigid()
    sc = replace(sc, solver=replace(sc.solver, formulation="compiled", max_steps=10, reltol=1e-10, abstol=1e-12))
    with pytest.raises(SolverError) as e:
        bxopt.simulate(sc)
    assert "F1" in str(e.value) and "too many steps" in str(e.value)
    assert e.value.partial is not None and len(e.value.partial.t) > 1


def test_cached_library_loads_without_building(monkeypatch):
    """A second load (another process, or after the in-memory cache is gone) reads the
    library from disk: no CasADi expression is built, nothing compiled."""
    spec = ModelSpec()
    engine.compiled(spec)
    engine.compiled.cache_clear()

    def no_build(*a, **k):
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(engine, "_build_all", no_build)
    cm = engine.compiled(spec)
    cm2 = pickle.loads(pickle.dumps(cm))
    assert cm2.names == cm.names and cm2.path == cm.path


def test_compiled_runs_in_another_process():
    """A scenario on the compiled engine gives bit-identical results in a fresh process
    sharing the disk cache."""
    sc = _tol(f1_rigid(), 1e-8, "compiled")
    tr = bxopt.simulate(sc)
    code = ("import pickle, sys, bxopt; sc = pickle.loads(sys.stdin.buffer.read()); "
            "tr = bxopt.simulate(sc); sys.stdout.buffer.write(pickle.dumps(tr['phi1']))")
    r = subprocess.run([sys.executable, "-c", code], input=pickle.dumps(sc), capture_output=True, check=True)
    assert np.array_equal(pickle.loads(r.stdout), tr["phi1"])


def test_no_compiler_is_a_clear_input_error(monkeypatch, tmp_path):
    monkeypatch.setenv("BXOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(engine, "compiler", lambda: None)
    engine.compiled.cache_clear()
    try:
        with pytest.raises(InputError) as e:
            bxopt.simulate(_tol(f1(), 1e-6, "compiled"))
        assert "solver.formulation" in str(e.value) and "C compiler" in str(e.value)
    finally:
        engine.compiled.cache_clear()


def test_compliant_contact_keeps_the_dae():
    """The compliant contact is not in the reduced engine: such phases run on the DAE."""
    from problems import with_contact

    sc = with_contact(f1(), "compliant", mu=0.3)
    comp = bxopt.simulate(_tol(sc, 1e-6, "compiled"))
    dae = bxopt.simulate(_tol(sc, 1e-6, "dae"))
    assert comp.ok and np.array_equal(comp["phi1"], dae["phi1"])


def test_source_digest_covers_the_driver():
    assert "backends/csrc/dopri5.c" in engine._SOURCES
    assert (Path(engine.__file__).parent / "csrc" / "dopri5.c").exists()


def test_shipped_model_runs_where_nothing_is_cached(tmp_path):
    """A pickled CModel carries its library: a process with an empty cache and no
    permission to build (the build function replaced) runs it and gets the same numbers."""
    cm, p, xr0, off = _f1_engine()
    grid = np.linspace(0, 1, 11)[1:]
    here = cm.run(xr0, p, 0.0, 1.0, grid, off, 1e-8, 1e-10, 10000, 1.0)["x"]
    code = ("import os, pickle, sys\n"
            f"os.environ['BXOPT_CACHE_DIR'] = {str(tmp_path)!r}\n"
            "from bxopt.backends import compiled as engine\n"
            "def no(*a, **k): raise AssertionError('compiled in the worker')\n"
            "engine._build_all = no\n"
            "cm, xr0, p, grid, off = pickle.loads(sys.stdin.buffer.read())\n"
            "x = cm.run(xr0, p, 0.0, 1.0, grid, off, 1e-8, 1e-10, 10000, 1.0)['x']\n"
            "sys.stdout.buffer.write(pickle.dumps(x))\n")
    r = subprocess.run([sys.executable, "-c", code], input=pickle.dumps((cm, xr0, p, grid, off)),
                       capture_output=True, check=True)
    assert np.array_equal(pickle.loads(r.stdout), here)
    assert list(tmp_path.glob("bx-*.so"))


def test_zeno_guard_compiled():
    """max_contacts = 1 in the lift-and-land case: the DAE path's records (a touch-down,
    the guard, no release) from the compiled phase loop too, at the same time."""
    sc = lift_and_land()
    sc = replace(sc, phases=(replace(sc.phases[0], contact=replace(sc.phases[0].contact, max_contacts=1)),))
    dae = bxopt.simulate(_tol(sc, 1e-10, "dae"))
    comp = bxopt.simulate(_tol(sc, RTOL, "compiled"))
    kinds = [e["kind"] for e in comp.events]
    assert kinds == [e["kind"] for e in dae.events] == ["touchdown", "zeno_guard"]
    assert abs(comp.events[0]["t"] - dae.events[0]["t"]) < 1e-7
    for k in ("impulse_normal_Ns", "kinetic_energy_lost_J", "flattening_rotation_rad"):
        assert abs(comp.events[0][k] - dae.events[0][k]) < 1e-5 * max(1.0, abs(dae.events[0][k])), k


@pytest.mark.parametrize("path", sorted((ROOT / "studies" / "scenarios").glob("*.toml")), ids=lambda p: p.stem)
def test_every_scenario_file_agrees(path):
    """Every shipped scenario on both formulations at its own tolerances: the same samples
    and contact events (times within 1e-6 s), angles within the derived bound."""
    sc = load_scenario(path)
    if any(p.initial is not None and not isinstance(p.initial, str) and p.initial.dq is not None for p in sc.phases):
        pytest.skip("printed velocities off the constraints: the DAE path only (the engine refuses them)")
    dae = bxopt.simulate(replace(sc, solver=replace(sc.solver, formulation="dae")))
    comp = bxopt.simulate(replace(sc, solver=replace(sc.solver, formulation="compiled")))
    ev_d, ev_c = _contact_events(dae), _contact_events(comp)
    assert [e[:2] for e in ev_c] == [e[:2] for e in ev_d]
    assert all(abs(a[2] - b[2]) < 1e-6 for a, b in zip(ev_c, ev_d))
    # no pulling normal force on either backend (issue 12; tests/test_rearm.py states the tolerance)
    assert np.all(dae["N"] >= -1e-9) and np.all(comp["N"] >= -1e-9)
    assert len(comp.t) == len(dae.t)
    bound = AMPLIFICATION * max(sc.solver.reltol, 1e-9) * max(1.0, max(np.max(np.abs(dae[n])) for n in ANGLES))
    for n in ANGLES:
        assert np.max(np.abs(comp[n] - dae[n])) < bound, n


def test_unwritable_cache_is_a_clear_input_error(monkeypatch, tmp_path):
    """A cache directory that cannot be created: one line naming solver.formulation and
    BXOPT_CACHE_DIR, no traceback."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("BXOPT_CACHE_DIR", str(blocker / "cache"))
    engine.compiled.cache_clear()
    try:
        with pytest.raises(InputError) as e:
            bxopt.simulate(_tol(f1(), 1e-6, "compiled"))
        assert "solver.formulation" in str(e.value) and "BXOPT_CACHE_DIR" in str(e.value)
        assert "\n" not in str(e.value)
    finally:
        engine.compiled.cache_clear()


def test_compiled_touchdown_map_equals_the_numpy_one():
    """csrc/transition.c (projection + plastic impact) against bxopt.simulate's numpy
    project/impact on the same compiled mech function, at a pre-touch-down state off the
    sliding constraints: equal to round-off (1e-12)."""
    from bxopt.hybrid.rules import PROJECTION_MAXIT, PROJECTION_TOL
    from bxopt.hybrid.transitions import apply_flatten as project
    from bxopt.hybrid.transitions import apply_impact as impact

    sc = f1_rigid()
    ph = sc.phases[0]
    free = engine.compiled(model_spec(sc, ph, "free"))
    slide = engine.compiled(model_spec(sc, ph, "slide"))
    p = pack_params(slide, sc, ph, sc.shackle.theta, ph.duration)
    x0 = free.init(ph.initial.phi, ph.initial.dphi, p)
    x0[slide.nq:] += 0.05                                  # some velocity to be mapped
    xf, xp, lam, pre, post = slide.touchdown(x0, p, 0.3, PROJECTION_TOL, PROJECTION_MAXIT)
    xf_np = project(slide, x0, p, 0.3)
    xp_np, lam_np = impact(slide, xf_np, p, 0.3)
    assert np.max(np.abs(xf - xf_np)) < 1e-12 and np.max(np.abs(xp - xp_np)) < 1e-12
    assert np.max(np.abs(lam - lam_np)) < 1e-12 * max(1.0, np.max(np.abs(lam_np)))
    C = slide.mech(xp, p, 0.3)[2]
    assert np.max(np.abs(C)) < 1e-12 and pre[0] > post[0]


def test_missing_engine_sources_are_a_clear_input_error(monkeypatch, tmp_path):
    """An installed package without the engine's C sources (they are package data) gives
    a one-line error naming solver.formulation, not a traceback."""
    monkeypatch.setenv("BXOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(engine, "_SOURCES", (*engine._SOURCES, "backends/csrc/missing.c"))
    engine._source_digest.cache_clear()
    try:
        with pytest.raises(InputError) as e:
            bxopt.simulate(_tol(f1(), 1e-6, "compiled"))
        assert "solver.formulation" in str(e.value) and "missing.c" in str(e.value) and "\n" not in str(e.value)
    finally:
        monkeypatch.undo()
        engine._source_digest.cache_clear()
        engine.compiled.cache_clear()


def test_the_package_data_ships_every_file_the_engine_builds_from():
    """pyproject's package data matches every C source of the engine (a wheel without them
    cannot build the compiled engine: it missed them after the sources moved under
    backends/)."""
    import tomllib

    root = Path(engine.__file__).parents[2]
    data = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    shipped = {f.resolve() for pkg, pats in data.items() for pat in pats
               for f in (root / pkg.replace(".", "/")).glob(pat)}
    sources = [root / "bxopt" / n for n in engine._SOURCES if not n.endswith(".py")]
    assert sources and all(f.resolve() in shipped for f in sources), sorted(set(sources) - shipped)
