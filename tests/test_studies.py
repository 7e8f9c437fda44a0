"""Every study runs headless at a small size and writes its files."""

import json

from studies import core_cases


def test_core_cases_writes_files(tmp_path):
    out = core_cases.main(tmp_path / "core", output_dt=0.01, plots=False)
    for case in core_cases.CASES:
        s = json.loads((out / case / "summary.json").read_text())
        assert s["status"] == "ok"
        assert s["residuals"]["C_max_m"] < 1e-8
        assert (out / case / "trajectory.csv").read_text().startswith("t [s],phase,theta [rad]")
    assert "| f1 |" in (out / "summary.md").read_text()
