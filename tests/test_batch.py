"""Batches: one pure function mapped over scenarios; failures recorded; pools agree."""

import json
from dataclasses import replace

import numpy as np
from problems import f1

from bxopt.batch import run_batch


def _birds(n, seed=0):
    rng = np.random.default_rng(seed)
    s = f1(output_dt=0.01)
    for _ in range(n):
        f = 1 + 0.1 * rng.uniform(-1, 1, 2)
        b = s.bird
        yield replace(s, bird=replace(b, m=tuple(np.array(b.m) * f[0]), L=tuple(np.array(b.L) * f[1]), I=()))


def test_batch_in_process_and_pool_agree(tmp_path):
    a = run_batch(_birds(6))
    b = run_batch(_birds(6), workers=2, out=tmp_path / "runs.jsonl", chunksize=2)
    assert a.n == b.n == 6 and a.n_ok == 6
    recs = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert [r["index"] for r in recs] == list(range(6))
    for ra, rb in zip(a.records, recs):
        assert ra["peaks"]["F_toe"]["value"] == rb["peaks"]["F_toe"]["value"]
    assert len({round(r["peaks"]["F_toe"]["value"], 6) for r in a.records}) == 6  # the birds differ


def test_batch_records_failures_and_goes_on():
    s = f1(output_dt=0.01)
    bad = replace(s, solver=replace(s.solver, reltol=1e-12, abstol=1e-14, max_steps=10))
    r = run_batch([s, bad, s])
    assert [x["status"] for x in r.records] == ["ok", "failed", "ok"]
    assert "phase F1 failed" in r.records[1]["message"]


def test_batch_records_any_exception_and_refuses_to_overwrite(tmp_path):
    import pytest

    from bxopt.errors import InputError

    s = f1(output_dt=0.01)
    r = run_batch([s, "not a scenario", s], out=tmp_path / "r.jsonl")
    recs = [json.loads(x) for x in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert [x["status"] for x in recs] == ["ok", "error", "ok"] and r.n == 3
    assert recs[1]["message"].startswith("TypeError")
    with pytest.raises(InputError, match="force"):
        run_batch([s], out=tmp_path / "r.jsonl")
    assert run_batch([s], out=tmp_path / "r.jsonl", force=True).n_ok == 1
