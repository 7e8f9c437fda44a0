"""Sensitivities: exact local ones against central differences; Sobol indices of Ishigami."""

import math
import tomllib

import numpy as np
import pytest
from problems import F1_TOML

from bxopt.sweep import Param, set_value

pytest.importorskip("SALib")


def test_sobol_indices_of_ishigami_within_their_confidence_intervals():
    """Ishigami y = sin x1 + 7 sin^2 x2 + 0.1 x3^4 sin x1 on [-pi, pi]^3, exact indices
    (Ishigami & Homma 1990; Saltelli et al. 2008): through our sampling (the unit design
    mapped by Param) and our analysis (SALib, 95 % bootstrap intervals), fixed seed."""
    from bxopt.sensitivity import analyze, problem, sample

    a, b = 7.0, 0.1
    V = a ** 2 / 8 + b * math.pi ** 4 / 5 + b ** 2 * math.pi ** 8 / 18 + 0.5
    V1 = 0.5 * (1 + b * math.pi ** 4 / 5) ** 2
    V2 = a ** 2 / 8
    V13 = b ** 2 * math.pi ** 8 * (1 / 18 - 1 / 50)
    S1 = [V1 / V, V2 / V, 0.0]
    ST = [(V1 + V13) / V, V2 / V, V13 / V]
    ps = [Param(f"x{i}", low=-math.pi, high=math.pi) for i in range(1, 4)]
    u = sample("sobol", ps, 2048, seed=11)
    X = np.column_stack([p.at(u[:, j]) for j, p in enumerate(ps)])
    Y = np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])
    r = analyze("sobol", problem(ps), X, Y, seed=11)
    for k in range(3):
        assert abs(r["S1"][k] - S1[k]) <= r["S1_conf"][k], (k, r["S1"][k], S1[k], r["S1_conf"][k])
        assert abs(r["ST"][k] - ST[k]) <= r["ST_conf"][k], (k, r["ST"][k], ST[k], r["ST_conf"][k])
        assert r["S1_conf"][k] < 0.06 and r["ST_conf"][k] < 0.06          # intervals tight enough to mean it
    Yp = np.sin(X[:, 1]) + a * np.sin(X[:, 0]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 1])   # x1, x2 swapped
    rp = analyze("sobol", problem(ps), X, Yp, seed=11)
    assert abs(rp["S1"][0] - S1[0]) > rp["S1_conf"][0]                   # a mixed-up column would fail


def _old_readings(d):
    """Scenario dict ``d`` under bxopt's readings before issue 12 (the finger as printed,
    rest at the start, a 1 ms release dwell), checked equal to ``readings.old_readings``."""
    import copy

    from bxopt.config import scenario_from_dict
    from bxopt.readings import old_readings

    d = copy.deepcopy(d)
    before = scenario_from_dict(d)
    for ph in d["phase"]:
        ph.setdefault("finger", {})["direction"] = "as-printed"
        ph.setdefault("contact_params", {})["min_dwell"] = 1e-3
    d.setdefault("joints", {})["rest"] = "initial"
    assert scenario_from_dict(d) == old_readings(before)
    return d


def test_local_sensitivities_agree_with_central_differences():
    """Exact (IDAS forward sensitivities on MX) against central differences of simulate, on
    Table 4-2's F-1 without contact (one event-free phase). Tolerances tight (reltol 1e-10)
    so the differences' noise, ~reltol / h = 1e-6, is small: 1e-5 of each output's largest
    derivative; the finger's start moves the pulse's edges (an if_else in the force) that
    IDAS steps over without error control of the sensitivities (CasADi 3.8.2 never reads
    fsens_err_con), so it is held to 3e-4. The duration is 0.2205 s so that +-h does not
    change the number of output samples (a sampled peak is differentiated at its fixed
    normalized sample). Pinned to the readings before issue 12 (``_old_readings``), which
    the tolerances were set under: under the default readings (finger toward the pivot)
    the central differences of peak.F_toe_n in joints.damping[3] (0.005 N m s/rad, so a
    5e-7 step) are noise-bound: at h = 2.5e-5, 1e-4, 4e-4 they scatter by 5e-3 N m s/rad
    around the exact -29.5009, up to 2e-5 of the row's largest derivative.
    """
    from bxopt.sensitivity import local_sensitivities

    d = _old_readings(tomllib.loads(F1_TOML.read_text()))
    for k, v in (("phase[0].duration", 0.2205), ("phase[0].finger.start", 0.002), ("solver.reltol", 1e-10),
                 ("solver.abstol", 1e-12)):
        d = set_value(d, k, v)
    names = ["shackle.D", "shackle.theta_deg", "phase[0].finger.peak", "phase[0].finger.start",
             "phase[0].duration", "bird.m[3]", "bird.L[1]", "bird.a", "joints.k[0]", "joints.damping[3]",
             "joints.rest_deg[2]"]
    ex = local_sensitivities(d, names, method="idas")
    fd = local_sensitivities(d, names, method="fd", h=1e-4)
    assert ex.method == "idas" and fd.method == "fd"
    np.testing.assert_allclose(ex.y, fd.y, rtol=1e-12)                    # the same nominal peaks as simulate
    for k, o in enumerate(ex.outputs):
        scale = np.abs(ex.J[k]).max()
        err = np.abs(ex.J[k] - fd.J[k]) / scale
        for i, n in enumerate(names):
            assert err[i] <= (3e-4 if n == "phase[0].finger.start" else 1e-5), (o, n, ex.J[k, i], fd.J[k, i])
    top = ex.ranked("peak.F_toe")
    assert abs(top[0][1]) >= abs(top[-1][1])
    e = ex.elasticity[0]
    i = names.index("phase[0].finger.peak")
    assert e[i] == pytest.approx(ex.J[0, i] * 25.35 / ex.y[0], rel=1e-12)


def test_local_sensitivities_through_a_touchdown_agree_with_central_differences():
    """Table 4-2's F-1 with rigid contact: the peaks sit on the touch-down's sample, so the
    derivatives go through the event (bxopt.gradients, event time implicit). Against
    central differences of simulate at reltol 1e-11 (step 2e-4 relative, noise ~1e-7):
    1e-5 of each output's largest derivative, as the gradients' own tests. Pinned to the
    readings before issue 12 (``_old_readings``), where every peak sits on the touch-down's
    sample: under the default readings the body touches down at 0.1545 s (released at
    once) and again at 0.1678 s, and peak.F_toe_n lies at t = 0.053 s, an interior sample
    of the free segment before the touch-down, which the differentiable run moves with
    the event time (normalized sampling) while simulate's differences hold it fixed."""
    from bxopt.sensitivity import local_sensitivities

    d = _old_readings(tomllib.loads((F1_TOML.parent / "f1_contact_table4-2.toml").read_text()))
    d["solver"].update(reltol=1e-11, abstol=1e-13)
    names = ["phase[0].finger.peak", "bird.m[3]"]
    ex = local_sensitivities(d, names, method="auto")
    assert ex.extra["per_name"] == {"phase[0].finger.peak": "gradients", "bird.m[3]": "gradients"}
    fd = local_sensitivities(d, names, method="fd", h=2e-4)
    np.testing.assert_allclose(ex.y, fd.y, rtol=1e-8)
    for k in range(len(ex.outputs)):
        scale = np.abs(fd.J[k]).max()
        assert np.all(np.abs(ex.J[k] - fd.J[k]) <= 1e-5 * scale), (ex.outputs[k], ex.J[k], fd.J[k])


def test_sensitivity_command_writes_the_report(tmp_path, capsys):
    """``bxopt sensitivity``: a Morris screening over a sweep's ranges and the exact local
    sensitivities at its base, one report with its figures and the inputs echoed; the local
    part says on stderr what it computes and when it is done."""
    import json

    from bxopt.cli import main

    f = tmp_path / "sens.toml"
    f.write_text(f'''
base = "{F1_TOML}"
method = "morris"
n = 4
seed = 3
outputs = ["peak.F_toe"]
[parameters]
"phase[0].finger.peak" = {{low = 20.0, high = 30.0}}
"joints.k[0]" = {{low = 0.8, high = 1.2}}
[sensitivity]
names = ["phase[0].finger.peak", "joints.k[0]", "bird.L[0]"]
''')
    assert main(["sensitivity", str(f), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "bxopt: local sensitivities of 6 outputs to 3 design values: IDAS forward sensitivities" in err
    assert "bxopt: done in " in err
    res = json.loads((tmp_path / "o" / "sensitivity.json").read_text())
    assert res["local"]["method"] == "idas" and res["global"]["n_cases"] == 12
    mu = res["global"]["indices"]["peak.F_toe"]["mu_star"]
    assert mu[0] > 0 and mu[1] > 0
    text = (tmp_path / "o" / "report.md").read_text()
    for fig in ("tornado.png", "indices.png", "scatter.png"):
        assert (tmp_path / "o" / fig).stat().st_size > 1000 and fig in text
    assert 'names = ["phase[0].finger.peak"' in text                     # the inputs echoed back
    assert main(["sensitivity", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2   # no silent overwrite
