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
            for k in ("err_max", "err_end", "ms", "ms_min", "ratio"):
                assert r[k] is not None and math.isfinite(r[k]) and r[k] >= 0, (case, m.key, k, r[k])
            assert r["nfev"] > 0
            if m.key.endswith("_jit"):
                # compiled and uncompiled integrators compute the same; compile time reported apart
                assert r["jit_compile_ms"] > 0 and r["jit_vs_nojit_max_diff"] <= 1e-12, (case, m.key)
        # the joint-ode formulation meets the accuracy target with error control
        jo = next(r for r in data["rows"] if r["case"] == case and r["key"] == "jo_int")
        assert jo["met"] and jo["err_max"] <= bench.TARGET
    h = data["hybrid"]
    keys = [r["key"] for r in h["rows"]]
    assert keys[:5] == ["cx_sim", "bx_sim", "lsoda", "dop853", "radau"]
    for r in h["rows"]:
        assert f"| F1 -> SF2a -> SF2b with contact (Table 4-2) | {r['method']} |" in md
        assert math.isfinite(r["ms"]) and r["ms"] > 0 and math.isfinite(r["err_max"]) and r["nfev"] > 0
    assert next(r for r in h["rows"] if r["key"] == "cx_sim")["met"]
    assert "touchdown" in h["reference_events"] and h["peer_events"] == h["reference_events"]
    # the independent numpy peer and bxopt's DAE agree far below the target
    assert h["reference_check"]["max"] < 1e-2 * bench.TARGET
    for b in data["build_compiled"]:
        assert b["build_ms"] > 0 and b["first_run_ms"] > 0
    cold = [b for b in data["build_compiled"] if b["mode"] == "cold"]
    cached = [b for b in data["build_compiled"] if b["mode"] == "cached"]
    assert len(cold) == len(cached) == 2
    for key in ("batch_compiled", "batch_compiled_f1"):
        bc = data[key]
        assert bc["failed"] == 0 and bc["pool_vs_loop_max_abs_diff_N"] == 0.0, key
        assert bc["ok"] + bc["invalid"] == bc["n"] and bc["ok"] > 0, key
    bc = data["batch_compiled"]
    assert bc["failed"] == 0 and bc["pool_vs_loop_max_abs_diff_N"] == 0.0 and bc["warm_vs_loop_max_abs_diff_N"] == 0.0
    assert bc["ok"] + bc["invalid"] == bc["n"] and bc["ok"] > 0
    assert len(res["rows"]) == len(cases) * len(bench.METHODS)
    assert all(ri["agree"] for ri in data["reference"])
    b = data["batch"]
    assert b["failed"] == 0 and b["pool_vs_loop_max_abs_diff"] == 0.0
    for k in ("loop_runs_per_s", "pool_runs_per_s"):
        assert math.isfinite(b[k]) and b[k] > 0
    bj = data["batch_joint_ode"]
    assert bj["failed"] == 0 and bj["pool_vs_loop_max_abs_diff"] == 0.0 and bj["workers"] == 2
    for k in ("loop_runs_per_s", "pool_runs_per_s", "pool_runs_per_s_with_startup", "compile_s"):
        assert math.isfinite(bj[k]) and bj[k] > 0, k
    assert bj["final_err_vs_tight_max"] < 1e-4
    assert "Batch, joint-ode + jit" in md
    assert all(math.isfinite(v) for k, v in data["build"].items() if k.endswith("_ms"))
