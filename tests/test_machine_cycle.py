"""studies/machine_cycle.py runs headless at a small size and writes its table."""

import csv

from studies import __main__ as job
from studies import machine_cycle


def test_machine_cycle_writes_its_table(tmp_path):
    out = machine_cycle.main(tmp_path / "mc", output_dt=0.005, plots=False, birds=("medium",),
                             laws=("constant-rate", "cycloidal"))
    rows = list(csv.DictReader((out / "peaks.csv").open()))
    assert [(r["bird"], r["law"], r["status"]) for r in rows] == [("medium", "constant-rate", "ok"),
                                                                   ("medium", "cycloidal", "ok")]
    for r in rows:
        assert float(r["peak_F_toe_N"]) > 0 and r["phase"] in ("F1", "SF2a", "SF2b")
    ramp, smooth = rows
    assert float(ramp["max_impulse_toe_Ns"]) > 1.0 and ramp["max_impulse_kind"] == "motion_stop"
    assert "| medium | cycloidal |" in (out / "README.md").read_text()
    assert job.STUDIES["machine_cycle"] is machine_cycle
