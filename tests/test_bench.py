"""The benchmark script runs in quick mode and writes a complete table (no timing asserts)."""

import json
import math

from studies.bench import bench


def test_bench_quick_writes_complete_table(tmp_path):
    res = bench.main(out=tmp_path, quick=True)
    md = (tmp_path / "bench.md").read_text()
    data = json.loads((tmp_path / "bench.json").read_text())
    cases = [label for key, label, _ in bench.CASE_SLOTS if key != "contact"]
    for case in cases:
        for m in bench.METHODS:
            assert f"| {case} | {m.label} |" in md, (case, m.label)
            rows = [r for r in data["rows"] if r["case"] == case and r["key"] == m.key]
            assert len(rows) == 1
            r = rows[0]
            for k in ("err_max", "err_end", "ms", "ratio"):
                assert r[k] is not None and math.isfinite(r[k]) and r[k] >= 0, (case, m.key, k, r[k])
            assert r["nfev"] > 0
    assert "| F1 -> SF2a -> SF2b with contact (Table 4-2) | bxopt simulate() (whole, events) |" in md
    h = data["hybrid"]
    assert math.isfinite(h["ms"]) and h["ms"] > 0 and math.isfinite(h["err_max"])
    assert "touchdown" in h["events"]
    assert len(res["rows"]) == len(cases) * len(bench.METHODS)
    assert all(ri["agree"] for ri in data["reference"])
    b = data["batch"]
    assert b["failed"] == 0 and b["pool_vs_loop_max_abs_diff"] == 0.0
    for k in ("loop_runs_per_s", "pool_runs_per_s"):
        assert math.isfinite(b[k]) and b[k] > 0
    assert all(math.isfinite(v) for k, v in data["build"].items() if k.endswith("_ms"))
