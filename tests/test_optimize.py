"""bxopt.optimize on a one-variable problem whose optimum a fine scan of the simulator finds.

studies/problems/f1_finger_start.toml: the finger pulse's start in F-1 with rigid contact
(the peak includes the touch-down's impact). One optimization (~20 s) is shared by the
tests of this module.

The problem was built on bxopt's readings before issue 12 (the phase shortened to 0.12 s
around a touch-down at ~0.08 s), and the tests pin it to them (``_old_readings``: the
finger as printed, rest at the start, a 1 ms release dwell; checked equal to
``bxopt.readings.old_readings``): under the default readings the finger pushes toward the
pivot, the body touches down only at ~0.15 s (after the shortened phase ends), and over
0.2 s the scan's peak rises monotonically from the bound 0 with a chattering sequence
(touch-down, release at once, touch-down again), so no interior one-variable optimum.
Under the old readings a scan at 5 ms steps has its minimum inside (at ~0.03 s), one
touch-down throughout.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bxopt.cli import main
from bxopt.gradients import apply_design, design_value
from bxopt.optimize import InfeasibleError, load_problem, objective, optimize, trajectory_peak
from bxopt.simulate import simulate

PROBLEM = "studies/problems/f1_finger_start.toml"


def _old_readings(problem):
    """The problem's base under the readings before issue 12 (module doc), in place."""
    from bxopt.config import scenario_from_dict
    from bxopt.readings import old_readings

    raw = problem.base
    before = scenario_from_dict(raw)
    for ph in raw["phase"]:
        ph.setdefault("finger", {})["direction"] = "as-printed"
        ph.setdefault("contact_params", {})["min_dwell"] = 1e-3
    raw["joints"]["rest"] = "initial"
    assert scenario_from_dict(raw) == old_readings(before)
    return problem


@pytest.fixture(scope="module", params=["ipopt", "sqp"])
def solved(request):
    """The one-variable problem solved by each of the polish's NLP solvers (solver.nlp)."""
    problem = _old_readings(load_problem(PROBLEM))
    problem.solver.nlp = request.param
    return problem, optimize(problem)


def test_finds_the_fine_scans_optimum(solved):
    """A scan of the simulator (compiled engine) at 0.25 ms steps over the bound: the NLP's
    optimum lies within one step of the scan's best point, with a peak no higher than
    the scan's (1e-4 relative: the engines agree to ~1e-6, the sampled peak's curvature
    over a quarter step is ~1e-4)."""
    problem, r = solved
    raw = dict(problem.base)
    raw["solver"] = dict(raw["solver"], formulation="compiled")
    obj = objective(problem.objective)
    xs = np.arange(0.0, 0.06 + 1e-12, 0.00025)
    peaks = [trajectory_peak(obj, simulate(apply_design(raw, {"phase[0].finger.start": x})))[0] for x in xs]
    k = int(np.argmin(peaks))
    x_opt = r.design["phase[0].finger.start"]
    assert 0.0 < xs[k] < 0.06                       # an interior optimum: the test can fail
    assert abs(x_opt - xs[k]) <= 0.00025 + 1e-9
    assert r.peak_sim <= peaks[k] * (1 + 1e-4)
    assert r.peak_sim < r.peak_base


def test_resimulated_peak_and_sequence_agree(solved):
    """The NLP's peak (its largest sample term) against the event-driven re-simulation at
    the same design: 1e-3 relative or better (the issue's bound), the same events."""
    _, r = solved
    assert r.sequence_agrees
    assert r.agreement_rel <= 1e-3
    assert r.peak_nlp == pytest.approx(r.peak_sim, rel=1e-3)
    assert r.ipopt["success"]


def test_every_constraint_holds(solved):
    """Each constraint group within IPOPT's feasibility tolerance (scaled units), and on
    the re-simulated trajectory: the guards (gap >= 0 before the touch-down, N >= 0 after,
    to 1e-9 m / 1e-9 N) and the bound s* on every sample and impact."""
    problem, r = solved
    for name, rec in r.constraints.items():
        assert rec["max_violation"] <= 1e-6, name
    assert {"events", "peak", "guard_gap", "guard_N"} <= set(r.constraints)
    tr = r.trajectories["opt"][0]
    td = [e["t"] for e in tr.events if e["kind"] == "touchdown"]
    assert len(td) == 1
    before, after = tr.t < td[0], tr.t > td[0]
    assert np.min(tr["gap"][before]) >= -1e-9
    assert np.min(tr["N"][after]) >= -1e-9
    obj = objective(problem.objective)
    assert trajectory_peak(obj, tr)[0] <= r.peak_nlp * (1 + 1e-3)
    for v in problem.variables:
        assert v.lower <= r.design[v.name] <= v.upper


def test_outputs(solved, tmp_path):
    from bxopt.optimize.report import write_outputs

    problem, r = solved
    files = write_outputs(r, problem, tmp_path, map_n=0)
    d = json.loads((tmp_path / "optimum.json").read_text())
    assert d["design"] == r.design and d["ipopt"]["iterations"] >= 1 and "timings" not in d
    assert d["constraints"]["events"]["count"] == 1 and math.isfinite(d["constraints"]["events"]["multiplier"])
    assert {f.name for f in files} >= {"optimum.json", "requirement.png", "convergence.png"}


def test_infeasible_cycle_time_is_a_message(tmp_path, capsys):
    """1000 birds per minute leave 0.06 s for a 0.12 s phase: the infeasibility names the
    constraint (no crash, no IPOPT run through restoration), from Python and the CLI."""
    problem = load_problem(PROBLEM)
    problem.birds_per_minute = 1000.0
    problem.solver.global_stage = "none"
    with pytest.raises(InfeasibleError, match="cycle_time cannot hold.*0.12 s.*0.06 s"):
        optimize(problem)
    p = tmp_path / "p.toml"
    text = open(PROBLEM).read().replace('base = "../scenarios/', f'base = "{Path("studies/scenarios").resolve()}/')
    text = text.replace("[solver]", "[constraints]\nbirds_per_minute = 1000.0\n\n[solver]")
    p.write_text(text.replace('global = "scan"', 'global = "none"'))
    assert main(["optimize", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cycle_time" in err[0]


def test_lse_variant_and_birds_side_by_side():
    """The NLP for two birds at once (one design, each bird's switching times and samples
    side by side) and the smooth log-sum-exp objective: at the start point it lies between
    the true peak and the peak + ln(N)/beta (N terms), the bound that makes its gap to
    the true peak known; the epigraph form's s starts at the true peak."""
    import casadi as ca

    from bxopt.gradients import DifferentiableRun
    from bxopt.optimize.transcription import run_channels, transcribe

    problem = _old_readings(load_problem(PROBLEM))
    problem.birds = ("small", "large")
    d0 = np.array([0.02])
    runs = [DifferentiableRun(raw, problem.names, channels=run_channels(problem), values={problem.names[0]: 0.02})
            for _, raw in problem.bird_bases()]
    tr = transcribe(problem, runs, d0)
    assert len(tr.tau_slices) == 2 and all(s.stop - s.start == 1 for s in tr.tau_slices)
    n_peak = dict((n, s.stop - s.start) for n, s in tr.groups)["peak"]
    assert n_peak == sum(r.n_samples + len(r.impacts) for r in runs)
    terms = np.asarray(tr.terms(tr.x0)).ravel()
    assert tr.objective_value(tr.x0[tr.s_index]) == pytest.approx(np.max(terms))
    assert np.allclose(np.concatenate(tr.taus(tr.x0)), np.concatenate([r.tau0 for r in runs]), rtol=1e-15)
    problem.smooth, problem.beta = "lse", 5.0
    tl = transcribe(problem, runs, d0)
    f = tl.objective_value(ca.Function("f", [tl.nlp["x"]], [tl.nlp["f"]])(tl.x0))
    assert np.max(terms) <= f <= np.max(terms) + math.log(terms.size) / 5.0


def _short_sqp_polish(max_iter: int):
    """The one-variable problem for a polish of ``max_iter`` SQP iterations from its base
    design (no global stage, one round), and that start."""
    problem = _old_readings(load_problem(PROBLEM))
    problem.solver.global_stage = "none"
    problem.solver.max_iter = max_iter
    problem.solver.outer_rounds = 1
    problem.solver.nlp = "sqp"
    start = np.clip([design_value(problem.base, n) for n in problem.names], [v.lower for v in problem.variables],
                    [v.upper for v in problem.variables])
    return problem, start


def test_a_polish_whose_result_resimulates_higher_keeps_its_start(monkeypatch):
    """The rule that a polish never returns a design worse than where it began: the SQP cut
    to one iteration from the base design (a feasible step down), with the re-simulation made
    to report every design but the start 1 N higher, so the round keeps its start, verified
    by the start's own re-simulation. (IPOPT's first iterate here violates the switching
    condition, which the same rule rejects.)"""
    from bxopt.optimize import solve
    from bxopt.optimize.solve import bird_runs, evaluate_design

    problem, start = _short_sqp_polish(1)

    def worse_elsewhere(pr, bases, d):
        ev = evaluate_design(pr, bases, d)
        return ev if np.array_equal(np.asarray(d), start) else {**ev, "peak": ev["peak"] + 1.0}

    monkeypatch.setattr(solve, "evaluate_design", worse_elsewhere)
    r = optimize(problem)
    assert r.ipopt["kept_start"] and r.ipopt["iterations"] == 1
    np.testing.assert_allclose([r.design[n] for n in problem.names], start, rtol=0, atol=1e-15)
    ev = evaluate_design(problem, bird_runs(problem, "dae"), start)
    assert r.peak_sim == pytest.approx(ev["peak"], rel=1e-12)
    assert r.rounds[0]["kept"] == "start" and "above the start's" in r.rounds[0]["reason"]


def test_a_rejected_last_point_falls_back_to_the_best_verified_iterate(monkeypatch):
    """When the solver's last point is not taken (here: its re-simulation made to report 1 N
    more), the round takes the best earlier iterate that meets every constraint and whose
    own re-simulation is below the start's: the design is one of the solver's iterates, its
    reported peak is its honest re-simulation, and it is below the start's. (The SQP: its
    iterates from a feasible start stay feasible; the rule is the solver's registry entry's
    alike.)"""
    from bxopt.optimize import solve
    from bxopt.optimize.solve import bird_runs, evaluate_design

    problem, start = _short_sqp_polish(3)
    state = {"after_start": False, "spoiled": None}
    iterates: list = []
    real_iterates = solve._Iterates

    class Keep(real_iterates):
        def eval(self, arg):
            iterates.append(problem.variables[0].lower + (problem.variables[0].upper - problem.variables[0].lower)
                            * float(np.asarray(arg[0]).ravel()[0]))
            return super().eval(arg)

    def spoil_last(pr, bases, d):
        ev = evaluate_design(pr, bases, d)
        at_start = bool(np.array_equal(np.asarray(d), start))
        if state["after_start"] and not at_start and state["spoiled"] is None:
            state["spoiled"] = np.array(d, dtype=float)          # IPOPT's last point
            return {**ev, "peak": ev["peak"] + 1.0}
        state["after_start"] = at_start or state["after_start"]
        return ev

    monkeypatch.setattr(solve, "_Iterates", Keep)
    monkeypatch.setattr(solve, "evaluate_design", spoil_last)
    r = optimize(problem)
    assert state["spoiled"] is not None and r.rounds[0]["taken"].startswith("iterate ")
    k = int(r.rounds[0]["taken"].split()[1])
    d = np.array([r.design[n] for n in problem.names])
    assert d[0] == pytest.approx(iterates[k], rel=1e-12) and not np.array_equal(d, state["spoiled"])
    honest = evaluate_design(problem, bird_runs(problem, "dae"), d)
    start_peak = evaluate_design(problem, bird_runs(problem, "dae"), start)["peak"]
    assert r.peak_sim == pytest.approx(honest["peak"], rel=1e-12) and r.peak_sim < start_peak


def test_birds_side_by_side_on_two_cores_give_the_runs_own_numbers():
    """``bxopt.optimize.parallel.JointGraph`` (the birds' graphs in a fork pool): its value
    and its Jacobian are each run's own, evaluated in this process (the value bit for bit;
    the Jacobian from the same forward pass, so to round-off), and the NLP built on it has the
    constraint values and Jacobian of the NLP built on the graphs directly (IDAS's forward
    sensitivities then run with other seed groupings, so their steps differ: measured 9e-9
    of the largest entry; the bound 1e-6 is the integration tolerance's level)."""
    import casadi as ca

    from bxopt.gradients import DifferentiableRun
    from bxopt.optimize.parallel import JointGraph
    from bxopt.optimize.transcription import run_channels, transcribe

    problem = _old_readings(load_problem(PROBLEM))
    problem.birds = ("small", "large")
    d0 = np.array([0.02])
    runs = [DifferentiableRun(raw, problem.names, channels=run_channels(problem), values={problem.names[0]: 0.02})
            for _, raw in problem.bird_bases()]
    joint = JointGraph(runs, workers=2)
    try:
        x = np.concatenate([d0] + [r.tau0 for r in runs])
        ref = np.concatenate([np.asarray(v).ravel() for r in runs for v in r.graph(r.d0, r.tau0)])
        np.testing.assert_array_equal(np.asarray(joint(x)).ravel(), ref)
        J = joint.jacobian_at(x)
        col = 1
        row = 0
        for r in runs:
            for Jo in r.graph_jacobian(r.d0, r.tau0):
                m = Jo.shape[0]
                if m == 0:                  # an output this run does not have (no at-once release)
                    continue
                np.testing.assert_allclose(J[row:row + m, 0], Jo[:, 0], rtol=0, atol=1e-12 * max(1, np.abs(Jo).max()))
                np.testing.assert_allclose(J[row:row + m, col:col + r.tau0.size], Jo[:, 1:], rtol=0,
                                           atol=1e-12 * max(1, np.abs(Jo).max()))
                row += m
            col += r.tau0.size
        ta, tb = transcribe(problem, runs, d0, joint), transcribe(problem, runs, d0)
        for t in (ta, tb):
            t.fg = ca.Function("fg", [t.nlp["x"]], [t.nlp["g"], ca.jacobian(t.nlp["g"], t.nlp["x"])])
        (ga, Ja), (gb, Jb) = ([np.asarray(v) for v in t.fg(t.x0)] for t in (ta, tb))
        np.testing.assert_array_equal(ga, gb)
        assert np.max(np.abs(Ja - Jb)) <= 1e-6 * np.max(np.abs(Jb))
    finally:
        joint.close()


# ---------------------------------------------------------------------------- a population's tail
def test_tail_mean_is_the_cvar():
    """``objectives.tail_mean`` against the sorted-sample formula of the mean of the worst
    (1 - alpha) share (the k-th largest peak taken in part), which it must equal to
    round-off; it bounds numpy's percentile from above, is the worst bird once
    (1 - alpha) n <= 1, and for uniform peaks on [0, 1] tends to (1 + alpha) / 2 (within
    5e-3 at 20000 samples: the sampling error is ~1e-3)."""
    from bxopt.optimize.objectives import over_birds, tail_mean

    rng = np.random.default_rng(4)
    for n in (3, 7, 20):
        x = rng.random(n) * 10
        for q in (50.0, 75.0, 90.0):
            share = (1 - q / 100) * n
            xs = np.sort(x)[::-1]
            k = math.ceil(share - 1e-12)
            ref = (np.sum(xs[:k - 1]) + (share - (k - 1)) * xs[k - 1]) / share
            assert tail_mean(x, q) == pytest.approx(ref, rel=1e-12, abs=1e-12)
            assert tail_mean(x, q) >= np.percentile(x, q) - 1e-12
            if share <= 1:
                assert tail_mean(x, q) == pytest.approx(x.max(), rel=1e-12)
    assert tail_mean(rng.random(20000), 80.0) == pytest.approx(0.9, abs=5e-3)
    assert over_birds([1.0, 3.0, 2.0], None) == 3.0


def _population(problem, n: int = 3, percentile: float = 50.0):
    """The problem over n population birds at the size quantiles (1/2n, 3/2n, ...), each
    starting at the base's F-1 angles (a given posture: the old readings rest at the start),
    the objective their tail mean above the percentile."""
    from bxopt.sweep import Population

    phi = tuple(problem.base["phase"][0]["initial"]["phi_deg"])
    problem.population = Population(posture="explicit", phi_deg_small=phi, phi_deg_large=phi, rest_follows=False)
    problem.population_n, problem.percentile = n, percentile
    problem.__post_init__()
    return problem


@pytest.fixture(scope="module")
def tail_solved():
    problem = _population(_old_readings(load_problem(PROBLEM)))
    return problem, optimize(problem)


def test_population_tail_optimum_is_the_fine_scans(tail_solved):
    """Three birds, the tail mean above their median (the worst bird's peak and half the
    second's, over 1.5): a scan of the simulator at 0.25 ms steps (compiled engine) has its
    minimum inside the bound, and the NLP's optimum lies within one step of it, no higher
    (1e-4 relative, as for one bird); the NLP's tail mean agrees with the re-simulated
    one to 1e-3 (the issue's bound), and the reported distribution is the re-simulated
    birds' own (the tail mean, numpy's percentile)."""
    from bxopt.optimize.objectives import tail_mean
    from bxopt.optimize.solve import bird_runs, evaluate_design

    problem, r = tail_solved
    bases = bird_runs(problem, "compiled")
    xs = np.arange(0.0, 0.06 + 1e-12, 0.00025)
    vals = [evaluate_design(problem, bases, np.array([x]))["peak"] for x in xs]
    k = int(np.argmin(vals))
    assert 0.0 < xs[k] < 0.06
    assert abs(r.design["phase[0].finger.start"] - xs[k]) <= 0.00025 + 1e-9
    assert r.peak_sim <= vals[k] * (1 + 1e-4)
    assert r.peak_sim < r.peak_base
    assert r.agreement_rel <= 1e-3 and r.sequence_agrees
    peaks = [b["peak_opt"] for b in r.birds]
    assert len(peaks) == 3 and r.tail["percentile"] == 50.0
    assert r.tail["opt"]["tail_mean"] == pytest.approx(tail_mean(peaks, 50.0), rel=1e-12)
    assert r.tail["opt"]["percentile_value"] == pytest.approx(np.percentile(peaks, 50.0), rel=1e-12)
    assert r.peak_sim == pytest.approx(r.tail["opt"]["tail_mean"], rel=1e-12)
    assert r.tail["opt"]["worst"] > r.peak_sim > r.tail["opt"]["percentile_value"]


def test_population_problem_file_and_its_errors(tmp_path):
    """[population] in a problem file: n birds at the quantiles of the size distribution
    (masses those of ``bxopt.sweep.bird_of_size``), each with the sweep's posture setting;
    bad input names its field."""
    from bxopt.errors import InputError
    from bxopt.sweep import bird_of_size

    scen = Path("studies/scenarios").resolve()
    text = open(PROBLEM).read().replace('base = "../scenarios/', f'base = "{scen}/')
    pop = '[population]\nn = 4\nsize = { dist = "uniform", low = 0.0, high = 1.0 }\nposture = "rest"\n\n'
    p = tmp_path / "p.toml"
    p.write_text(text.replace("[objective]\n", pop + "[objective]\npercentile = 75\n"))
    pr = load_problem(p)
    bases = pr.bird_bases()
    assert pr.bird_sizes() == pytest.approx([0.125, 0.375, 0.625, 0.875], rel=1e-12)
    for (label, raw), s in zip(bases, pr.bird_sizes()):
        assert raw["bird"]["m"] == pytest.approx(bird_of_size(s)["m"], rel=1e-12)
        assert raw["phase"][0]["initial"] == "rest" and label == f"s={s:.3f}"
    for bad, field in ((text.replace("[objective]\n", pop.replace("n = 4", "n = 1") + "[objective]\n"), "population.n"),
                       (text.replace("[objective]\n", "[objective]\npercentile = 100\n"), "objective.percentile"),
                       (text.replace("[objective]\n", "[objective]\npercentile = 90\n"), "objective.percentile"),
                       (text.replace("[objective]\n", pop.replace('posture = "rest"', 'sampling = "lhs"')
                                     + "[objective]\n"), "population.sampling"),
                       ('birds = ["small"]\n' + text.replace("[objective]\n", pop + "[objective]\n"), "population")):
        p.write_text(bad)
        with pytest.raises(InputError) as e:
            load_problem(p)
        assert e.value.field == field, (field, str(e.value))


def test_population_outputs(tail_solved, tmp_path):
    """optimum.json carries the birds' distribution at both designs; birds.png is written."""
    from bxopt.optimize.report import write_outputs

    problem, r = tail_solved
    files = write_outputs(r, problem, tmp_path, map_n=0)
    d = json.loads((tmp_path / "optimum.json").read_text())
    assert d["tail"]["percentile"] == 50.0 and set(d["tail"]) == {"percentile", "base", "opt"}
    assert d["tail"]["opt"]["tail_mean"] == pytest.approx(d["peak_sim"], rel=1e-12)
    assert "birds.png" in {f.name for f in files}


class _FailingGraph:
    """A stand-in for a run's graph whose integration fails as IDAS does."""

    def n_out(self):
        return 1

    def numel_out(self, i):
        return 2

    def __call__(self, d, tau):
        raise RuntimeError('Error in Function::call for \'run_graph\'\n.../idas_interface.cpp:620: IDACalcIC returned '
                           '"IDA_LINESEARCH_FAIL". Consult IDAS documentation.')


class _FailingRun:
    d0, tau0, graph = np.zeros(1), np.zeros(0), _FailingGraph()

    def graph_jacobian(self, d, tau):
        return self.graph(d, tau)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_bird_integration_is_nan_to_ipopt_and_recorded(workers):
    """When a bird's integration fails inside the birds-side-by-side graph (in this
    process or in a worker), its value and Jacobian are NaN (IPOPT's invalid point, as a
    failing integrator Function is in one process) and the failure's last line is kept;
    nothing is raised through CasADi's callback (which would print a Python traceback)."""
    from bxopt.optimize.parallel import JointGraph

    jg = JointGraph([_FailingRun(), _FailingRun()], workers=workers)
    try:
        assert np.all(np.isnan(np.asarray(jg(np.zeros(1)))))
        assert np.all(np.isnan(jg.jacobian_at(np.zeros(1))))
        assert len(jg.failures) == 2 and "IDA_LINESEARCH_FAIL" in jg.failures[0]
    finally:
        jg.close()


def test_population_random_sampling_is_seeded():
    """``sampling = "random"``: the sizes are the sweep population's draws for the seed (the
    same seed the same birds, another seed others), inside the distribution's range."""
    from bxopt.sweep import Population

    pr = load_problem(PROBLEM)
    pr.population = Population(dist="uniform", low=0.2, high=0.8, posture="explicit",
                               phi_deg_small=(15.0, 58.38, 55.27, 4.89), phi_deg_large=(15.0, 58.38, 55.27, 4.89))
    pr.population_n, pr.population_sampling, pr.population_seed = 5, "random", 3
    pr.__post_init__()
    a = pr.bird_sizes()
    assert a == pr.bird_sizes() and len(a) == 5 and all(0.2 <= x <= 0.8 for x in a)
    assert a == pytest.approx(list(pr.population.sizes(5, np.random.default_rng(3))), rel=0)
    pr.population_seed = 4
    assert pr.bird_sizes() != a


def test_free_samples_after_a_release_are_guarded_as_the_simulator_arms_them():
    """The NLP's gap guard follows the simulator's touch-down rule (bxopt.hybrid.rules):
    after a release the touch-down is armed only once the gap has reached REARM_GAP at a
    sample point, and until then fires only below -REARM_GAP, so those free samples are
    guarded by gap >= -REARM_GAP and all others by gap >= 0. (Guarded by 0, the cycle's large
    bird started the NLP infeasible, at -6.4e-8 m just after its release, and IPOPT moved
    the peak from 52 to 186 N.) The case: the SF-2b contact file at D = 0.195 m (touch-down,
    slide, release); the arming sample is read off simulate's own trajectory."""
    import casadi as ca

    from bxopt.gradients import DifferentiableRun, load_raw
    from bxopt.hybrid.rules import REARM_GAP, armed_from
    from bxopt.optimize.problem import Problem, Variable
    from bxopt.optimize.solve import FEAS_TOL
    from bxopt.optimize.transcription import _gap_floor, run_channels, transcribe

    raw = load_raw(Path(__file__).parents[1] / "studies" / "scenarios" / "sf2b_contact_table4-2.toml")
    raw["shackle"]["D"] = 0.195
    pr = Problem(base=raw, variables=[Variable("shackle.D", 0.19, 0.2, "a test's range")])
    run = DifferentiableRun(raw, pr.names, channels=run_channels(pr))
    assert [sg.mode for sg in run.segs] == ["free", "slide", "free"]
    tr = run.trajectory
    t_rel = next(e["t"] for e in tr.events if e["kind"] == "release")
    after = np.flatnonzero(tr.t >= t_rel)[1:]         # the free mode's samples from the release on
    k = armed_from(tr["gap"][after])
    assert 1 <= k < after.size
    floor = _gap_floor(run)
    n_before = len(run.segs[0].s_grid) + len(run.segs[1].s_grid)
    expect = np.zeros(run.n_samples)
    expect[n_before:n_before + k] = -REARM_GAP
    np.testing.assert_array_equal(floor, expect)
    t = transcribe(pr, [run], run.d0)
    g = np.asarray(ca.Function("g", [t.nlp["x"]], [t.nlp["g"]])(t.x0)).ravel()
    sl = dict(t.groups)["guard_gap"]
    assert np.min(g[sl] - t.lbg[sl]) >= -FEAS_TOL


def test_unknown_nlp_solver_names_the_field(tmp_path):
    from bxopt.errors import InputError

    src = Path(PROBLEM).read_text()
    base = (Path(PROBLEM).parent / "../scenarios").resolve()
    f = tmp_path / "p.toml"
    assert "[solver]" in src
    text = src.replace('base = "../scenarios/', f'base = "{base}/')
    f.write_text(text.replace("[solver]", '[solver]\nnlp = "newton"'))
    with pytest.raises(InputError, match=r"solver\.nlp.*ipopt, sqp"):
        load_problem(f)
    f.write_text(text.replace("[solver]", '[solver]\ncompiled_dae = "yes"'))
    with pytest.raises(InputError, match=r"solver\.compiled_dae.*true or false"):
        load_problem(f)


def test_sequence_check_compares_event_times_not_only_kinds():
    """The re-simulation "agrees with the NLP's sequence" only if its touch-downs and
    releases fall at the NLP's switching times (within EVENT_TIME_TOL = 0.1 ms): on the
    machine cycle a grazing contact kept the kinds (release, touch-down) and moved the
    touch-down from the NLP's 0.262 s to 0.193 s. Here: the SF-2b contact case's own
    switching times agree; the touch-down's moved by 1 ms does not, and the note names it."""
    from bxopt.gradients import DifferentiableRun, load_raw
    from bxopt.optimize.problem import Problem, Variable
    from bxopt.optimize.solve import EVENT_TIME_TOL, _sequence_check, evaluate_design

    raw = load_raw(Path(__file__).parents[1] / "studies" / "scenarios" / "sf2b_contact_table4-2.toml")
    raw["shackle"]["D"] = 0.195
    pr = Problem(base=raw, variables=[Variable("shackle.D", 0.19, 0.2, "a test's range")])
    run = DifferentiableRun(raw, pr.names)
    ev = evaluate_design(pr, [("base", raw)], run.d0)
    tau = run.evaluate()["tau"]
    assert _sequence_check(ev, [run], [tau]) == (True, "")
    assert _sequence_check(ev, [run], [tau + 0.5 * EVENT_TIME_TOL])[0]
    moved = tau.copy()
    moved[0] += 1e-3
    same, note = _sequence_check(ev, [run], [moved])
    assert not same and "touchdown" in note
