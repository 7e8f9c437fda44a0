"""Trajectory's summaries: peaks skip NaN samples (a failed run's partial may hold some)."""

import numpy as np

from bxopt.results import Trajectory


def _traj(y):
    t = np.linspace(0.0, 1.0, len(y))
    zeros = np.zeros(len(y))
    ch = {n: zeros for n in ("F_toe_x", "F_toe_y", "F_toe_t", "F_toe_n", "F_body_x", "F_body_y", "M_body",
                             "tau1", "tau2", "tau3", "tau4")}
    ch = dict(ch, tau2=np.asarray(y, dtype=float), F_toe_x=np.asarray(y, dtype=float))
    return Trajectory(t, np.array(["F1"] * len(y)), ch, {n: "N" for n in ch}, [])


def test_peak_is_the_largest_magnitude_and_its_time():
    tr = _traj([0.0, -3.0, 2.0, 1.0])
    assert tr.peak("tau2") == (3.0, 1.0 / 3.0)
    assert tr.peaks()["F_toe"]["value"] == 3.0
    assert tr.peaks(["tau2", "nothing"]) == {"tau2": tr.peaks()["tau2"]} and tr.peaks([]) == {}
    both = tr.peaks(n for n in ("tau2", "F_toe"))                        # any iterable, read once
    assert both == {"F_toe": tr.peaks()["F_toe"], "tau2": tr.peaks()["tau2"]}


def test_peak_skips_nan_samples():
    tr = _traj([0.5, np.nan, -2.5, 1.0])
    assert tr.peak("tau2") == (2.5, 2.0 / 3.0)
    assert tr.peaks()["F_toe"]["value"] == 2.5


def test_a_run_builds_its_scenario_dict_only_when_read():
    """``Trajectory.scenario`` is a ``ScenarioRecord``: simulate does not build the scenario's
    dict form (0.28 ms of a sweep's case); read, it is ``scenario_to_dict``'s, and
    summary.json carries it as a plain dict."""
    import json

    from bxopt import load_scenario, simulate
    from bxopt.config import ScenarioRecord, scenario_to_dict

    sc = load_scenario("studies/scenarios/f1_table4-2.toml")
    tr = simulate(sc)
    assert isinstance(tr.scenario, ScenarioRecord) and tr.scenario._dict is None
    ref = scenario_to_dict(sc)
    assert dict(tr.scenario) == ref and tr.scenario["bird"]["m"] == ref["bird"]["m"]
    s = tr.summary()
    assert type(s["scenario"]) is dict and json.loads(json.dumps(s["scenario"], default=str)) is not None
    assert s["scenario"] == ref


def test_derived_channels_are_computed_once_when_first_read():
    """``results.Channels``: a derived group runs on the first read of any of its names,
    once; iteration and membership list it without running it; a pickle is a plain dict
    of every channel."""
    import pickle

    from bxopt.results import Channels

    calls = []

    def group():
        calls.append(1)
        return {"b": np.array([2.0]), "c": np.array([3.0])}

    ch = Channels({"a": np.array([1.0])}, [(("b", "c"), group)])
    assert list(ch) == ["a", "b", "c"] and len(ch) == 3 and "c" in ch and "d" not in ch and not calls
    assert ch["c"][0] == 3.0 and ch["b"][0] == 2.0 and len(calls) == 1
    back = pickle.loads(pickle.dumps(ch))
    assert type(back) is dict and list(back) == ["a", "b", "c"] and back["b"][0] == 2.0
    try:
        ch["d"]
    except KeyError:
        pass
    else:
        raise AssertionError("an unknown channel must raise KeyError")


def test_a_runs_head_swing_and_readings_equal_their_functions():
    """simulate's lazily derived head and Fc1 channels are the ones the head model and
    ``forces.channels`` give on the run (read after the fact, bit for bit), and a sweep's
    peak of F_toe does not read them."""
    from bxopt import load_scenario, simulate
    from bxopt.model import forces
    from bxopt.simulate import HEAD_UNITS

    sc = load_scenario("studies/scenarios/f1_table4-2.toml")
    tr = simulate(sc)
    assert tr.channels._done == {}
    tr.peaks(["F_toe"])
    assert tr.channels._done == {}
    fc, _ = forces.channels(tr)
    for n, y in fc.items():
        assert np.array_equal(tr[n], y), n
    assert all(n in tr.channels and tr.units[n] == u for n, u in HEAD_UNITS.items())
    assert np.all(np.isfinite(tr["head_X"])) and tr["head_X"].shape == tr.t.shape


def test_rows_are_the_matrix_rows_by_name():
    """``results.Rows``: a channel is its row of the matrix (a view, so the phase loop's
    in-place offsets show), in the names' order; a pickle is a plain dict."""
    import pickle

    from bxopt.results import Rows

    m = np.arange(6.0).reshape(3, 2)
    r = Rows(["a", "b", "c"], m)
    assert list(r) == ["a", "b", "c"] and len(r) == 3 and "b" in r and "d" not in r
    m[1] += 10.0
    assert np.array_equal(r["b"], [12.0, 13.0])
    back = pickle.loads(pickle.dumps(r))
    assert type(back) is dict and np.array_equal(back["c"], [4.0, 5.0])


def test_a_scenarios_cached_hash_is_its_fields_and_never_pickled():
    """``Scenario.__hash__`` keeps the fields' hash on the object (the caches a run looks it
    up in); equal scenarios hash equal, a pickle carries no hash (another process seeds
    string hashes differently), and a changed copy hashes by its own fields."""
    import dataclasses
    import pickle

    from bxopt import load_scenario

    sc = load_scenario("studies/scenarios/f1_table4-2.toml")
    h = hash(sc)
    assert h == hash(tuple(getattr(sc, f.name) for f in dataclasses.fields(sc))) and hash(sc) == h
    back = pickle.loads(pickle.dumps(sc))
    assert "_hash" not in back.__dict__ and back == sc and hash(back) == h
    other = dataclasses.replace(sc, g=9.7)
    assert "_hash" not in other.__dict__ and other != sc
    assert hash(other) == hash(tuple(getattr(other, f.name) for f in dataclasses.fields(other)))


def test_a_summary_of_some_sections_is_those_of_the_whole_and_computes_no_other(monkeypatch):
    """``summary(only)`` holds exactly the asked top-level keys, equal to the whole
    summary's; the sections not asked are not computed (a sweep's summary outputs)."""
    from bxopt import load_scenario, simulate

    tr = simulate(load_scenario("studies/scenarios/three_functions_table4-2.toml"))
    whole = tr.summary()
    part = tr.summary(["residuals", "events"])
    assert list(part) == ["residuals", "events"] and part == {k: whole[k] for k in part}
    assert len(whole) == 13 and "peak_report" in whole
    monkeypatch.setattr(Trajectory, "peak_report", lambda self: (_ for _ in ()).throw(AssertionError("computed")))
    assert tr.summary(["residuals"])["residuals"] == whole["residuals"]
