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
