"""studies/calibration.py in its quick mode: writes its files; every residual is the
relative difference of a run's output to the quoted number; the derivative-free minimizer
finds the minimum of a known function."""

import json

import numpy as np
import pytest

from studies import calibration


def test_nelder_mead_finds_a_known_minimum():
    """On the unit box, a shifted quadratic's minimum (0.3, 0.7) to 1e-3."""
    x, f, n = calibration.nelder_mead(lambda u: float(((u - [0.3, 0.7]) ** 2).sum()), np.array([0.9, 0.1]),
                                      iters=300, tol=1e-12)
    assert np.allclose(x, [0.3, 0.7], atol=1e-3) and f < 1e-6 and n > 10


def test_calibration_quick_writes_residuals(tmp_path):
    out = calibration.main(tmp_path / "cal", quick=True)
    doc = json.loads((out / "calibration.json").read_text())
    r = doc["f1"][0]
    for k in calibration.F1_KEYS:
        thesis = calibration.QUOTED[k][0]
        assert r["residuals"][k] == pytest.approx((r["fitted"][k] - thesis) / abs(thesis))
    assert r["cost"] == pytest.approx(sum(v * v for v in r["residuals"].values()))
    assert r["cost"] <= sum(v * v for v in r["reference_residuals"].values()) + 1e-12   # never worse than its start
    assert (out / "README.md").read_text().count("## ") >= 4
    rows = json.loads((out / "comparison.json").read_text())["rows"]
    assert {x["id"] for x in rows} >= {f"cal_{k}" for k in calibration.F1_KEYS}
