"""The p declaration (bxopt.hybrid.param_vector), the design-variable table and the public phase
API (bxopt.design)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from problems import ROOT, chain_mapped, f1_then_sf2b

import bxopt
from bxopt import design
from bxopt.backends import compiled as engine
from bxopt.backends.idas import channels, integrate
from bxopt.hybrid.param_vector import declared
from bxopt.hybrid.phases import model_spec, pack_params, phase_duration, phase_modes
from bxopt.model.side import ModelSpec, build_model

THREE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"
SPECS = [ModelSpec(), ModelSpec(mode="slide"), ModelSpec(mode="compliant"), ModelSpec(finger="table", n_table=3),
         ModelSpec(joint_law="thesis"), ModelSpec(plane="XZ"), ModelSpec(plane="XZ", mode="wall_left"),
         ModelSpec(plane="XZ", mode="wall_right")]


def _raw(path=THREE) -> dict:
    return tomllib.loads(path.read_text())


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.plane}-{s.mode}-{s.finger}-{s.joint_law}")
def test_every_entry_of_p_is_declared_once(spec):
    """Each model's p names are exactly the declared names of its plane (no entry without
    a unit and a source, no declared entry a model lacks)."""
    m = build_model(spec)
    decl = declared(spec)
    assert set(m.names) == set(decl) and len(m.names) == len(set(m.names))
    for n in m.names:
        assert decl[n].unit and decl[n].source in ("scenario", "phase", "start", "interval")


def test_pack_params_unchanged_against_the_former_hand_kept_values():
    """A few entries against the scenario's own fields (independent of the declaration)."""
    sc = bxopt.load_scenario(THREE)
    ph = sc.phases[0]
    m = build_model(model_spec(sc, ph, "slide"))
    p = pack_params(m, sc, ph, sc.shackle.theta, 0.2, t_off=0.05)
    assert p[m.index("T")] == 0.2 and p[m.index("t_off")] == 0.05 and p[m.index("D")] == sc.shackle.D
    assert p[m.index("I1")] == sc.bird.I[0] and p[m.index("rest3")] == sc.joints.rest[2]
    assert p[m.index("F_peak")] == ph.finger.peak and p[m.index("mu")] == ph.contact.mu
    pa = sc.phases[1]
    mx = build_model(model_spec(sc, pa, "free"))
    px = pack_params(mx, sc, pa, 0.0, 0.1, slope=0.5, plan=(pa.pallet.L_t, pa.pallet.L_b))
    assert px[mx.index("theta_p")] == 0.5 and px[mx.index("L_t")] == pa.pallet.L_t
    py = pack_params(mx, sc, pa, 0.0, 0.1, slope=0.5)          # no lengths given: the bird's, projected
    assert py[mx.index("L_b")] == pytest.approx(sc.bird.L[3] * math.cos(0.5), rel=1e-15)
    assert px[mx.index("I4p")] == pytest.approx(sc.bird.m[3] * (sc.bird.a ** 2 + sc.bird.c ** 2) / 5, rel=1e-15)
    assert px[mx.index("w_l")] == 1e3            # no walls


@pytest.fixture(scope="module")
def three():
    raw = _raw()
    sc = bxopt.scenario_from_dict(raw)
    setups = design.phase_setups(sc)
    return raw, sc, setups, design.design_table(raw, setups=setups)


def _repack(sc, setups):
    """p of every phase and mode with phase 0's start from sc itself and later phases' held."""
    out = {}
    for su in setups:
        k, st = su.index, su.start
        ph = sc.phases[k]
        if k == 0:
            st = design.phase_setup(sc, 0).start
        T = st.T if k == 0 else phase_duration(ph, st.slope)
        for m in phase_modes(ph):
            model = build_model(model_spec(sc, ph, m))
            out[(k, m)] = pack_params(model, sc, ph, st.theta0, T, yaw=st.yaw, slope=st.slope, plan=st.plan)
    return out


def test_design_table_equals_setting_the_name_and_repacking(three):
    """For every design name: set it (1e-3 relative away) in the dict form, rebuild and
    re-pack p of every phase and mode; the change equals the table's d p / d value times
    the step for every entry the table lists, and no entry outside the table changes.
    Tolerance 1e-3 of the change: the nonlinear entries (inertias) are quadratic, their
    second-order term is step / 2 = 5e-4 of the change; the affine ones agree to 1e-9."""
    raw, sc, setups, table = three
    p0 = _repack(sc, setups)
    assert set(table) == set(design.design_names(raw))
    for name, uses in table.items():
        v0 = design.design_value(raw, name, sc)
        dv = 1e-3 * max(abs(v0), 1e-3)
        try:
            sc1 = design.apply_design(raw, {name: v0 + dv})
        except bxopt.InputError:
            dv = -dv
            sc1 = design.apply_design(raw, {name: v0 + dv})
        p1 = _repack(sc1, setups)
        listed = {(u.phase, u.mode, u.index): u.dp_dvalue for u in uses}
        for key, pk in p0.items():
            dp = p1[key] - pk
            for j in range(pk.size):
                lin = listed.get((key[0], key[1], j), 0.0) * dv
                assert abs(dp[j] - lin) <= 1e-3 * abs(lin) + 1e-14 * max(1.0, abs(pk[j])), (name, key, j, dp[j], lin)
        assert name.startswith("head.") or uses, name


def test_design_table_known_derivatives(three):
    """Derivatives by hand: degrees -> rad, the slender rod's inertia m L^2 / 12."""
    raw, sc, _, table = three
    th = [u for u in table["shackle.theta_deg"] if u.entry == "theta0" and u.phase == 0]
    assert th and all(u.dp_dvalue == pytest.approx(math.pi / 180, rel=1e-9) for u in th)
    i1 = [u for u in table["bird.m[0]"] if u.entry == "I1"]
    assert i1 and all(u.dp_dvalue == pytest.approx(sc.bird.L[0] ** 2 / 12, rel=1e-9) for u in i1)
    d = {(u.phase, u.mode) for u in table["shackle.D"] if u.entry == "D"}
    assert d == {(k, m) for k, ph in enumerate(sc.phases) for m in phase_modes(ph)}
    # phase 2 starts from phase 1's end: its theta0 is carried, not in shackle.theta_deg's entries
    assert all(u.phase == 0 for u in table["shackle.theta_deg"])
    assert "theta0" in table["shackle.D"][-1].carried


def test_apply_design_on_a_preset_list():
    raw = _raw()
    assert "L" not in raw["bird"]
    sc = design.apply_design(raw, {"bird.L[1]": 0.1, "phase[2].omega": 9.0})
    base = bxopt.scenario_from_dict(raw)
    assert sc.bird.L == (base.bird.L[0], 0.1, base.bird.L[2], base.bird.L[3])
    assert sc.phases[2].omega == 9.0 and "L" not in raw["bird"]          # the given dict is not changed
    with pytest.raises(bxopt.InputError):
        design.apply_design(raw, {"shackle.D": -1.0})
    with pytest.raises(bxopt.InputError):
        design.design_value(raw, "phase[7].omega")


def _compare_phase(tr, su, upto: float | None = None):
    """Integrate the setup's start mode from x0 with p over its grid and compare with the
    trajectory's samples of that phase (before ``upto``, phase-local s)."""
    sol = su.scenario.solver
    model, p, grid = su.model(), su.p(), su.grid
    if upto is not None:
        grid = grid[su.T * grid <= upto]
        p = p.copy()
    res = integrate(model, p, su.x0, grid, sol.reltol, sol.abstol, sol.max_steps)
    ch = channels(model, p, grid, res["x"], res["W"])
    part = tr.select(su.phase.name)
    n = len(grid)
    assert np.allclose(part.t[:n] - su.start.t_start, su.T * grid, rtol=0, atol=1e-12)
    for c in ("J5x", "J5y", "phi1", "dphi3", "F_toe_x", "gap"):
        assert np.max(np.abs(ch[c] - part[c][:n])) < 1e-9 * max(1.0, np.max(np.abs(ch[c]))), c


def test_phase_api_reproduces_simulate_side_plane_chain():
    sc = f1_then_sf2b()
    tr = bxopt.simulate(sc)
    setups = design.phase_setups(sc)
    assert [su.index for su in setups] == [0, 1] and setups[1].start.t_start == pytest.approx(tr.phases[0].t_end)
    _compare_phase(tr, setups[1])
    one = design.phase_setup(sc, 1)
    assert np.array_equal(one.x0, setups[1].x0) and np.array_equal(one.p(), setups[1].p())
    names = [e.name for e in one.entries()]
    assert names == list(one.model().names) and {e.unit for e in one.entries() if e.name == "omega"} == {"rad/s"}


def test_phase_api_reproduces_simulate_through_mapped_starts():
    """F-1 (rigid) -> SF-2a (mapped start: the plan projection and the plastic map) ->
    SF-2b (mapped: corotation, plastic map): each later phase's x0 and p integrate to the
    trajectory simulate wrote (up to the phase's first event)."""
    sc = chain_mapped()
    tr = bxopt.simulate(sc)
    setups = design.phase_setups(sc)
    for su in setups[1:]:
        ev = [e["t"] - su.start.t_start for e in tr.events if e.get("phase") == su.phase.name
              and e["kind"] != "phase_start"]
        _compare_phase(tr, su, upto=min(ev) if ev else None)
    with pytest.raises(bxopt.InputError):
        setups[1].p("slide")
    with pytest.raises(bxopt.InputError):
        design.phase_setup(sc, 3)


@pytest.mark.skipif(engine.compiler() is None, reason="no C compiler")
def test_phase_api_compiled_formulation_gives_the_same_starts():
    """The compiled backend's phase starts agree with the DAE's to integration error."""
    sc = chain_mapped()
    a = design.phase_setups(sc)
    b = design.phase_setups(replace(sc, solver=replace(sc.solver, formulation="compiled")))
    for x, y in zip(a, b):
        assert x.mode == y.mode
        assert np.max(np.abs(x.p() - y.p())) < 1e-5         # the carried start values
        # two integrators' end states (reltol 1e-8, global error up to ~100 x reltol)
        assert np.all(np.abs(x.x0 - y.x0) <= 1e-6 * np.maximum(1.0, np.abs(x.x0)))


def test_register_adds_an_entry_family_once():
    """Another module declares its p entries with register (a toy family here): they are
    declared for their plane, and a second declaration of a name is refused."""
    from bxopt.hybrid import param_vector as pv

    toy = pv.Entry("toy{n}", "1", "phase", ("XY",), lambda sc, ph, st, n: float(n), "a toy family",
                   count=lambda spec: 2)
    pv.register(toy)
    try:
        assert {"toy0", "toy1"} <= set(pv.declared(ModelSpec())) and "toy0" not in pv.declared(ModelSpec(plane="XZ"))
        sc = bxopt.load_scenario(THREE)
        vals = pv.param_values(ModelSpec(), sc, sc.phases[0], 0.5, 0.1)
        assert vals["toy1"] == 1.0
        with pytest.raises(ValueError):
            pv.register(toy)
    finally:
        pv.PARAMS.remove(toy)


def test_generated_packing_equals_the_declared_value_functions():
    """``param_vector``'s generated packing (expressions inlined, ``n`` bound) gives exactly
    what the entries' own functions give, entry by entry, for every shipped scenario's
    phases and modes (the motion laws' stages with the servo's mc{n}, the plan view) and
    a finger table (F_t{n}, F_v{n})."""
    from bxopt.hybrid import param_vector as pv
    from bxopt.hybrid.cycle import stages

    scs = [bxopt.load_scenario(f) for f in sorted((ROOT / "studies" / "scenarios").glob("*.toml"))]
    raw = _raw()
    raw["phase"][0]["finger"] = {"profile": "table", "times": [0.0, 0.03, 0.06], "values": [0.0, 20.0, 0.0],
                                 "lever": [0.011, 0.03]}
    scs.append(bxopt.scenario_from_dict(raw))
    checked = set()
    for sc in scs:
        for ph in sc.phases:
            for stage in ([s for s, _ in stages(ph)] if ph.motion is not None else [ph]):
                for mode in phase_modes(stage):
                    spec = model_spec(sc, stage, mode)
                    names = build_model(spec).names
                    st = pv.StartValues(theta0=0.3, T=0.2, t_off=0.01, yaw=0.2, slope=0.4 if spec.plane == "XZ"
                                        else None)
                    got = pv.param_vector(spec, names, sc, stage, 0.3, 0.2, t_off=0.01, yaw=0.2, slope=st.slope)
                    decl = pv.declared(spec)
                    want = [decl[n].function()(sc, stage, st, decl[n].names(spec).index(n)) for n in names]
                    assert got.tolist() == [float(v) for v in want], (sc.phases[0].name, stage.name, mode)
                    checked |= {n for n in names if decl[n].count is not None}
    assert {"F_t2", "F_v1", "mc0"} <= checked
