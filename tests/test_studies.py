"""Every study runs headless at a small size and writes its files."""

import json
import re

from studies import contact_cases, core_cases


def test_core_cases_writes_files(tmp_path):
    out = core_cases.main(tmp_path / "core", output_dt=0.01, plots=False)
    for case in core_cases.CASES:
        s = json.loads((out / case / "summary.json").read_text())
        assert s["status"] == "ok"
        assert s["residuals"]["C_max_m"] < 1e-8
        assert (out / case / "trajectory.csv").read_text().startswith("t [s],phase,theta [rad]")
    assert "| f1 |" in (out / "summary.md").read_text()


def test_contact_cases_writes_files(tmp_path):
    """Reduced: coarse grid, no figures, two stiffness factors in the sweep and one in the checks."""
    out = contact_cases.main(tmp_path / "contact", output_dt=0.01, plots=False, factors=(1.0, 10.0),
                             check_factors=(10.0,))
    for case in contact_cases.CASES:
        for model in contact_cases.MODELS:
            s = json.loads((out / f"{case}_{model}" / "summary.json").read_text())
            assert s["status"] == "ok"
            assert s["residuals"]["C_max_m"] < 1e-7
            assert (out / f"{case}_{model}" / "trajectory.csv").is_file()
    assert (out / "sweep.csv").read_text().count("\n") == 1 + 2 * 2 + (len(contact_cases.FAMILIES) - 2)
    text = (out / "README.md").read_text()
    rows = [ln for ln in text.split("## Comparison")[1].split("## Runs")[0].splitlines() if ln.startswith("| ")]
    head = [c.strip() for c in rows[0].strip("|").split(" | ")]
    i_r, i_c = head.index("ours rigid"), head.index("ours compliant")
    assert len(rows) == 2 + len(contact_cases.THESIS)
    for ln in rows[2:]:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", ln.strip().strip("|"))]
        float(cells[i_r]), float(cells[i_c])    # every "ours" cell is a number
