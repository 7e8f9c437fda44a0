"""bxopt.gradients: the differentiable run against the event-driven simulator.

Central differences of ``simulate`` are compared at tight tolerances (reltol 1e-11,
abstol 1e-13): at the shipped 1e-8 the simulator's adaptive steps make its outputs
non-smooth in the design at the 1e-8 level, i.e. 1e-3 relative noise in a difference
quotient of step 1e-5. With the step h = 1e-4 (relative) the truncation error of the
central difference is O(h^2) ~ 1e-8 relative; the tolerance is 1e-5 relative, as the
issue states for smooth quantities.
"""

import tempfile

import casadi as ca
import numpy as np
import pytest

import bxopt
from bxopt.errors import InputError
from bxopt.gradients import DifferentiableRun, apply_design, load_raw

TIGHT = {"reltol": 1e-11, "abstol": 1e-13}


def _raw(name, **solver):
    raw = load_raw(f"studies/scenarios/{name}.toml")
    raw["solver"].update(solver)
    return raw


#: shackle.D giving the shipped SF-2b contact case a contact segment (under the default
#: readings): touch-down at 0.0527 s, a 6 ms slide, release when N reaches 0 at 0.0589 s.
#: At the file's D = 0.178 m the contact pulls at once (release dwell 0): touch-down and
#: release at one instant (test_touchdown_released_at_once). (At D = 0.2 m IDACalcIC of
#: the free segment's forward sensitivities fails at the tight tolerances; at 0.205 m a
#: neighbour's touch-down is located only to |gap| = 1.5e-12 m.)
D_SLIDE = 0.195


def _slide_raw(**solver):
    raw = _raw("sf2b_contact_table4-2", **solver)
    raw["shackle"]["D"] = D_SLIDE
    return raw


def _sim_events(raw, names, d):
    tr = bxopt.simulate(apply_design(raw, dict(zip(names, d))))
    ev = [e for e in tr.events if e["kind"] in ("touchdown", "release")]
    return tr, ev


def _assert_toe_samples_match_central_differences(raw, names, run):
    """Every toe-force sample's derivative (``run.jacobian``, channels F_toe_x, F_toe_y)
    against central differences of simulate with the step 1e-4 relative, to 1e-5 of the
    largest difference quotient of each design variable. Returns the Jacobian."""
    J = run.jacobian()
    for j in range(len(names)):
        h = 1e-4 * abs(run.d0[j])
        e = np.zeros(len(names))
        e[j] = h
        tp, _ = _sim_events(raw, names, run.d0 + e)
        tm, _ = _sim_events(raw, names, run.d0 - e)
        fd = np.r_[tp["F_toe_x"] - tm["F_toe_x"], tp["F_toe_y"] - tm["F_toe_y"]] / (2 * h)
        assert np.max(np.abs(J[:, j] - fd)) <= 1e-5 * np.max(np.abs(fd)), names[j]
    return J


def test_values_equal_simulate():
    """At the base design the samples are simulate's samples (same times, same values).
    The graph integrates each segment to its event, simulate the first segment over the
    whole phase grid and truncates it: the adaptive steps differ, so the values agree
    to the integration tolerance (reltol 1e-8: a few 1e-6 N on forces of ~20 N, a gap
    of ~1e-9 m at the event, so the graph's own event time lies within ~1e-8 s of
    simulate's: the gap closes at 0.2 m/s). The case: the shipped SF-2b contact file at
    D = D_SLIDE, under the default readings (a touch-down, a slide, a release)."""
    raw = _slide_raw()
    run = DifferentiableRun(raw, ["shackle.D"])
    tr = run.trajectory
    assert [k for _, k, _ in run.events] == ["touchdown", "release"]
    y, res, imp, t, _, _ = (np.asarray(v).ravel() for v in run.graph(run.d0, run.tau0))   # at simulate's events
    np.testing.assert_allclose(t, tr.t, rtol=0, atol=1e-12)
    for c, v in run.split(y).items():
        np.testing.assert_allclose(v, tr[c], rtol=0, atol=1e-5 if c not in ("gap", "theta") else 1e-8)
    assert abs(res[0]) < 1e-8 and abs(res[1]) < 1e-5
    assert imp[0] == pytest.approx(tr.events[0]["avg_force_toe_N"], rel=1e-5)
    r = run.evaluate()                                                                    # its own event times
    np.testing.assert_allclose(r["tau"], run.tau0, rtol=0, atol=5e-8)
    assert np.max(np.abs(r["r"])) < 1e-9


def test_jacobian_through_touchdown_and_release():
    """d(event times, impact force, end-of-phase toe force)/d(D, omega) against central
    differences of simulate, through a touch-down and a release (the case of
    test_values_equal_simulate: D = D_SLIDE under the default readings).

    simulate's touch-down locator sometimes stops with the gap at -1.5e-9 m instead of
    ~1e-14 m (7.6e-9 s late; e.g. omega = 8.73 (1 + 1e-4)), which would dominate a
    difference quotient: the four neighbours' touch-downs must be located to
    |gap| < 1e-12 m, and that precondition is asserted. The step is 5e-5 relative: in
    this case the central difference's O(h^2) error of d(release time)/d(omega) is 1e-5
    relative at 2e-4 and quarters with each halving (the quotients at 4e-4 ... 5e-5
    converge to the analytic value)."""
    raw = _slide_raw(**TIGHT)
    names = ["shackle.D", "phase[0].omega"]
    run = DifferentiableRun(raw, names)
    r = run.evaluate(jacobian=True)
    n = run.n_samples
    for j in range(len(names)):
        h = 5e-5 * abs(run.d0[j])
        e = np.zeros(len(names))
        e[j] = h
        (tp, ep), (tm, em) = _sim_events(raw, names, run.d0 + e), _sim_events(raw, names, run.d0 - e)
        assert abs(ep[0]["gap_at_event_m"]) < 1e-12 and abs(em[0]["gap_at_event_m"]) < 1e-12
        fd = np.array([(a["t"] - b["t"]) / (2 * h) for a, b in zip(ep, em)]
                      + [(ep[0]["avg_force_toe_N"] - em[0]["avg_force_toe_N"]) / (2 * h),
                         (tp["F_toe_x"][-1] - tm["F_toe_x"][-1]) / (2 * h),
                         (tp["F_toe_y"][-1] - tm["F_toe_y"][-1]) / (2 * h)])
        an = np.r_[r["dtau"][:, j], r["dimp"][:, j], r["dy"][n - 1, j], r["dy"][2 * n - 1, j]]
        np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-9)


def test_touchdown_released_at_once():
    """The shipped SF-2b contact case at its D under the default readings: the contact
    pulls right after the impact, so simulate releases it at the touch-down's instant
    (release dwell 0). The run has one event (gap = 0), the touch-down map then free
    flight: samples as simulate's (tolerances of test_values_equal_simulate), and
    d(touch-down time, impact force, end-of-phase toe force)/d(D, omega) against central
    differences of simulate (tolerances of test_jacobian_through_touchdown_and_release,
    the same precondition asserted). The step is 5e-5 relative: the end force's second
    derivative in omega is large here, the central difference's O(h^2) error is 1.3e-5
    relative at 2e-4 and quarters with each halving (6e-7 at 5e-5)."""
    raw = _raw("sf2b_contact_table4-2")
    run = DifferentiableRun(raw, ["shackle.D"])
    tr = run.trajectory
    assert [k for _, k, _ in run.events] == ["touchdown"] and run.released_at_once == [True]
    assert [k for _, k in run.sequence] == ["touchdown", "release"]
    assert [sg.mode for sg in run.segs] == ["free", "free"]
    y, res, imp, t, _, _ = (np.asarray(v).ravel() for v in run.graph(run.d0, run.tau0))
    np.testing.assert_allclose(t, tr.t, rtol=0, atol=1e-12)
    for c, v in run.split(y).items():
        np.testing.assert_allclose(v, tr[c], rtol=0, atol=1e-5 if c not in ("gap", "theta") else 1e-8)
    assert abs(res[0]) < 1e-8
    assert imp[0] == pytest.approx(tr.events[0]["avg_force_toe_N"], rel=1e-5)

    raw = _raw("sf2b_contact_table4-2", **TIGHT)
    names = ["shackle.D", "phase[0].omega"]
    run = DifferentiableRun(raw, names)
    assert run.released_at_once == [True]
    r = run.evaluate(jacobian=True)
    n = run.n_samples
    for j in range(len(names)):
        h = 5e-5 * abs(run.d0[j])
        e = np.zeros(len(names))
        e[j] = h
        (tp, ep), (tm, em) = _sim_events(raw, names, run.d0 + e), _sim_events(raw, names, run.d0 - e)
        assert [x["kind"] for x in ep] == [x["kind"] for x in em] == ["touchdown", "release"]
        assert ep[0]["t"] == ep[1]["t"] and em[0]["t"] == em[1]["t"]
        assert abs(ep[0]["gap_at_event_m"]) < 1e-12 and abs(em[0]["gap_at_event_m"]) < 1e-12
        fd = np.array([(ep[0]["t"] - em[0]["t"]) / (2 * h),
                       (ep[0]["avg_force_toe_N"] - em[0]["avg_force_toe_N"]) / (2 * h),
                       (tp["F_toe_x"][-1] - tm["F_toe_x"][-1]) / (2 * h),
                       (tp["F_toe_y"][-1] - tm["F_toe_y"][-1]) / (2 * h)])
        an = np.r_[r["dtau"][:, j], r["dimp"][:, j], r["dy"][n - 1, j], r["dy"][2 * n - 1, j]]
        np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-9)


def test_jacobian_smooth_samples_and_callback():
    """A contact-free F-1 run (one segment on a fixed grid): every sample of the toe force
    against central differences of simulate, w.r.t. the finger pulse's start, duration
    and peak (edges placed between samples: an edge on a sample is a kink). The same
    Jacobian comes out of the CasADi Function (``run.function``)."""
    raw = _raw("f1_table4-2", **TIGHT)
    raw["phase"][0]["duration"] = 0.1
    raw["phase"][0]["finger"].update(start=0.0105, duration=0.0553)
    names = ["phase[0].finger.start", "phase[0].finger.duration", "phase[0].finger.peak"]
    run = DifferentiableRun(raw, names, channels=("F_toe_x", "F_toe_y"))
    J = _assert_toe_samples_match_central_differences(raw, names, run)
    d = ca.MX.sym("d", len(names))
    Jf = ca.Function("J", [d], [ca.jacobian(run.function(d), d)])
    np.testing.assert_allclose(np.asarray(Jf(run.d0)), J, rtol=0, atol=1e-12)


def test_nonlinear_design_variable_is_refused():
    raw = _raw("sf2b_contact_table4-2")
    with pytest.raises(InputError, match="bird.a"):
        DifferentiableRun(raw, ["bird.a"])


def test_jacobian_through_a_phase_start():
    """F-1 then SF-2b continuing from F-1's end (the pallet's start as a rigid rotation and
    a plastic impact, bxopt.hybrid.transitions): every toe-force sample against central
    differences of simulate w.r.t. D, omega_z and the finger's start (shortened phases,
    the pulse's edges between samples; tolerances as above)."""
    raw = _raw("f1_sf2b_table4-2", **TIGHT)
    raw["phase"][0]["duration"] = 0.08
    raw["phase"][1]["duration"] = 0.05
    raw["phase"][0]["finger"].update(start=0.0105, duration=0.0553)
    names = ["shackle.D", "phase[1].omega", "phase[0].finger.start"]
    run = DifferentiableRun(raw, names, channels=("F_toe_x", "F_toe_y"))
    assert run.trajectory.events[0]["kind"] == "phase_start"
    y = run.split(np.asarray(run.graph(run.d0, run.tau0)[0]).ravel())
    np.testing.assert_allclose(y["F_toe_x"], run.trajectory["F_toe_x"], rtol=0, atol=1e-9)
    _assert_toe_samples_match_central_differences(raw, names, run)


def _motion_raw(law: str = "modified-sine"):
    """F-1 (shortened, no contact) then SF-2b by a motion law from rest to vertical and a
    dwell: no contact events, so simulate's samples are fixed in each stage's normalized
    time as the graph's are, and every sample can be compared."""
    raw = _raw("f1_sf2b_table4-2", **TIGHT)
    raw["phase"][0]["duration"] = 0.08
    raw["phase"][0]["finger"].update(start=0.0105, duration=0.0553)
    ph = raw["phase"][1]
    ph.pop("omega")
    ph.pop("duration")
    ph["motion"] = {"law": law, "time": 0.0905}
    ph["dwell"] = 0.0405
    return raw


@pytest.mark.parametrize("law", ["modified-sine", "constant-rate"])
def test_jacobian_through_a_motion_law_and_its_stop(law):
    """A phase with a motion law (bxopt.hybrid.cycle: the motion, the stop's plastic map,
    the dwell) in the differentiable run: the samples equal simulate's, and every
    toe-force sample's derivative w.r.t. D, the motion time, the dwell and the finger's
    start agrees with central differences of simulate (tolerances as above). The
    constant rate starts with a velocity step and stops with another: both are plastic
    maps of the design (travel / time)."""
    raw = _motion_raw(law)
    names = ["shackle.D", "phase[1].motion.time", "phase[1].dwell", "phase[0].finger.start"]
    run = DifferentiableRun(raw, names, channels=("F_toe_x", "F_toe_y"))
    assert [sg.stage for sg in run.segs] == [0, 0, 1] and run.segs[2].after_stop
    assert [e["kind"] for e in run.trajectory.events] == ["phase_start", "motion_stop"]
    y, _, _, t, T, _ = (np.asarray(v).ravel() for v in run.graph(run.d0, run.tau0))
    np.testing.assert_allclose(t, run.trajectory.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.split(y)["F_toe_x"], run.trajectory["F_toe_x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(T, [0.08, 0.0905 + 0.0405], rtol=0, atol=1e-15)
    _assert_toe_samples_match_central_differences(raw, names, run)


def test_jacobian_from_a_resting_posture():
    """A phase that starts at the bird's resting posture (initial = "rest",
    bxopt.hybrid.posture) in the differentiable run: the posture is the root of the
    equations at rest, a Newton rootfinder of p, so the start moves with D and the
    motion (implicit-function theorem). SF-2b by a motion law from rest, no contact;
    every toe-force sample against central differences of simulate (which finds each
    neighbour's posture anew). (At this strongly folded posture, knee 155 deg, IDAS's
    forward sensitivities w.r.t. the body mass or a joint stiffness fail to converge,
    from the posture as from the same angles given: a limit of the sensitivity
    integration there; the posture's own derivative w.r.t. them matched central
    differences of simulate's postures when checked by hand.)"""
    raw = _motion_raw()
    raw["phase"] = [raw["phase"][1]]
    raw["phase"][0]["initial"] = "rest"
    names = ["shackle.D", "phase[0].motion.time", "phase[0].dwell"]
    run = DifferentiableRun(raw, names, channels=("F_toe_x", "F_toe_y"))
    assert run._starts[0].mode == "free"
    y = run.split(np.asarray(run.graph(run.d0, run.tau0)[0]).ravel())
    np.testing.assert_allclose(y["F_toe_x"], run.trajectory["F_toe_x"], rtol=0, atol=1e-9)
    _assert_toe_samples_match_central_differences(raw, names, run)


def test_release_at_once_pull_is_an_output():
    """A touch-down released at once (the shipped SF-2b contact case at its D): the graph's
    ``pull`` output is the contact's normal force right after the impact, negative (why
    simulate releases it), and its derivative w.r.t. D agrees with central differences of
    the graph itself (the event time moving with D through the implicit function); the NLP
    bounds it by 0 (``guard_pull``), so a design where the contact would hold is infeasible
    for that sequence."""
    raw = _raw("sf2b_contact_table4-2")
    run = DifferentiableRun(raw, ["shackle.D"])
    assert run.released_at_once == [True]
    r = run.evaluate(jacobian=True)
    assert r["pull"].shape == (1,) and r["pull"][0] < 0
    h = 1e-6
    fp, fm = (run.evaluate(run.d0 + s * h)["pull"][0] for s in (1, -1))
    assert r["dpull"][0, 0] == pytest.approx((fp - fm) / (2 * h), rel=1e-4)

    from bxopt.optimize import Problem, Variable
    from bxopt.optimize.transcription import run_channels, transcribe

    pb = Problem(base=raw, variables=[Variable("shackle.D", 0.17, 0.19, "test")])
    run = DifferentiableRun(raw, pb.names, channels=run_channels(pb))
    tr = transcribe(pb, [run], run.d0)
    groups = dict(tr.groups)
    assert "guard_pull" in groups and tr.ubg[groups["guard_pull"]].tolist() == [0.0]


def test_compiled_dae_equals_the_virtual_machine():
    """``compiled_dae``: the integrators call each mode's DAE compiled to C
    (``bxopt.backends.dae_library``). The case of test_jacobian_through_touchdown_and_release
    (a touch-down, a slide, a release): the graph's values and its forward sensitivities
    equal those of CasADi's virtual machine to 1e-12 relative (the same operations in the
    same order; measured bit-identical on this machine, the bound leaves room for a
    compiler that contracts multiply-adds)."""
    raw = _slide_raw()
    names = ["shackle.D", "phase[0].omega"]
    vm, cd = DifferentiableRun(raw, names), DifferentiableRun(raw, names, compiled_dae=True)
    assert cd.compiled_dae
    a, b = vm.graph_jacobian(vm.d0, vm.tau0), cd.graph_jacobian(cd.d0, cd.tau0)
    assert sum(x.size for x in a) > 1000
    for x, y in zip(a, b):
        assert x.shape == y.shape
        assert x.size == 0 or np.max(np.abs(x - y)) <= 1e-12 * max(1.0, np.max(np.abs(x)))
    ya, yb = (np.asarray(r.graph(r.d0, r.tau0)[0]).ravel() for r in (vm, cd))
    assert np.max(np.abs(ya - yb)) <= 1e-12 * np.max(np.abs(ya))
    # the simulation on the DAE backend with solver.compiled_dae (its trajectory): the same
    assert cd.scenario.solver.compiled_dae and not vm.scenario.solver.compiled_dae
    ta, tb = vm.trajectory, cd.trajectory
    np.testing.assert_array_equal(ta.t, tb.t)
    for c in ("F_toe_x", "F_toe_y", "gap", "N", "theta", "E_res"):
        assert np.max(np.abs(ta[c] - tb[c])) <= 1e-12 * max(1.0, np.max(np.abs(ta[c]))), c
    assert [e["t"] for e in ta.events] == pytest.approx([e["t"] for e in tb.events], abs=1e-13)


def test_dae_library_rebuilds_a_damaged_entry(tmp_path, monkeypatch, capsys):
    """A truncated library in the cache is never loaded: its checksum fails, it is rebuilt
    (said in one line) and the loaded Function equals the DAE it stands for (value and
    forward derivative)."""
    from bxopt.backends import dae_library
    from bxopt.model.side import ModelSpec, build_model

    monkeypatch.setenv("BXOPT_CACHE_DIR", str(tmp_path))
    f = build_model(ModelSpec()).dae
    k = dae_library.key(f)
    dae_library.prepare([f])
    so = tmp_path / f"bxdae_{k}.so"
    so.write_bytes(so.read_bytes()[:1000])
    g = dae_library.library(f)
    assert so.stat().st_size > 1000
    assert "does not match its checksum" in capsys.readouterr().err
    rng = np.random.default_rng(1)
    args = [rng.uniform(0.1, 1.0, f.size1_in(i)) for i in range(f.n_in())]
    for x, y in zip(f.call(args), g.call(args)):
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-12, atol=1e-12)
    seeds = [rng.normal(size=f.size1_in(i)) for i in range(f.n_in())]
    fa, fb = f.forward(1), g.forward(1)
    outs = f.call(args)
    for x, y in zip(fa.call(args + outs + seeds), fb.call(args + outs + seeds)):
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-10, atol=1e-10)


def test_compiled_dae_without_a_compiler(monkeypatch):
    """No C compiler: a run that asks for solver.compiled_dae is refused with the field named
    (as formulation "compiled" is); the optimizer, whose default asks for it, says so once
    and runs the DAE in CasADi's virtual machine."""
    from bxopt.backends import compiled
    from bxopt.optimize import load_problem, solve

    monkeypatch.setattr(compiled, "compiler", lambda: None)
    monkeypatch.setattr(solve, "compiler", lambda: None)
    monkeypatch.setenv("BXOPT_CACHE_DIR", tempfile.mkdtemp(prefix="bxopt-nocc-"))
    with pytest.raises(InputError, match=r"solver\.compiled_dae.*C compiler"):
        DifferentiableRun(_slide_raw(), ["shackle.D"], compiled_dae=True)
    raw = _slide_raw()
    raw["solver"]["compiled_dae"] = True
    with pytest.raises(InputError, match=r"solver\.compiled_dae.*C compiler"):
        bxopt.simulate(bxopt.scenario_from_dict(raw))
    problem = load_problem("studies/problems/table4-2_three_birds.toml")
    assert problem.solver.compiled_dae
    lines: list[str] = []
    plain = solve._without_compiler(problem, lines.append)
    assert not plain.solver.compiled_dae and problem.solver.compiled_dae      # the caller's problem kept
    assert len(lines) == 1 and "no C compiler" in lines[0]
    assert all(raw["solver"]["compiled_dae"] is False for _, raw in solve.bird_runs(plain, "dae"))


def test_compiled_dae_must_be_a_boolean():
    raw = _slide_raw()
    raw["solver"]["compiled_dae"] = "yes"
    with pytest.raises(InputError, match=r"solver\.compiled_dae.*true or false"):
        bxopt.scenario_from_dict(raw)
