"""Sweeps: design names applied by re-validation, rows on disk, nothing lost, pools agree."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from problems import ROOT

from bxopt.batch import map_tasks
from bxopt.config import scenario_from_dict
from bxopt.errors import InputError
from bxopt.sweep import (
    CHUNK_S,
    bird_of_size,
    cases,
    default_chunksize,
    load_spec,
    parse_spec,
    read_rows,
    set_value,
    sweep,
)

BASE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"


def _spec_text(method="lhs", n=24, extra=""):
    return textwrap.dedent(f"""
        base = "{BASE}"
        method = "{method}"
        n = {n}
        seed = 5
        outputs = ["peak.F_toe", "peak.F_toe_n", "touchdown.count", "touchdown[0].t",
                   "touchdown[0].avg_force_toe_N", "summary.residuals.C_max_m", "end.theta"]
        [fixed]
        "solver.formulation" = "compiled"
        [parameters]
        "shackle.D" = {{low = 0.165, high = 0.19}}
        "phase[2].omega" = {{low = 7.0, high = 10.0}}
        "bird.L[3]" = {{low = 0.058, high = 0.062}}
        {extra}
        """)


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_design_names_set_the_file_keys_and_revalidate():
    import tomllib

    d = tomllib.loads(BASE.read_text())
    base = scenario_from_dict(d)
    s = scenario_from_dict(set_value(d, "bird.L[2]", 0.085, base))      # a preset's list entry
    assert s.bird.L == (base.bird.L[0], base.bird.L[1], 0.085, base.bird.L[3])
    assert s.bird.I[2] == pytest.approx(s.bird.m[2] * 0.085 ** 2 / 12, rel=1e-14)   # inertia recomputed
    s = scenario_from_dict(set_value(d, "bird.m", 2.0, base))           # total mass, in proportion
    assert sum(s.bird.m) == pytest.approx(2.0, rel=1e-14)
    assert s.bird.m[0] / s.bird.m[3] == pytest.approx(base.bird.m[0] / base.bird.m[3], rel=1e-14)
    s = scenario_from_dict(set_value(d, "phase[2].omega", 7.5, base))
    assert s.phases[2].omega == 7.5 and d["phase"][2]["omega"] == 8.73   # the base dict is not touched
    with pytest.raises(InputError, match=r"phase\[0\].finger.peak"):     # every check of the file applies
        scenario_from_dict(set_value(d, "phase[0].finger.peak", -1.0, base))
    with pytest.raises(InputError, match="out of range"):
        set_value(d, "bird.L[4]", 0.1, base)
    with pytest.raises(InputError, match="shackle.Dx"):
        scenario_from_dict(set_value(d, "shackle.Dx", 0.1, base))


def test_a_cases_unchanged_tables_are_reused_and_its_changed_ones_validated():
    """``config.TableMemo``: a case parsed with its base's memo equals the case parsed
    alone; the tables it shares with the base (by identity) are the base's parsed objects;
    a table it replaced is validated like any other (a bad value is refused naming it)."""
    import tomllib

    from bxopt.config import TableMemo

    d = tomllib.loads(BASE.read_text())
    memo = TableMemo(d)
    base = memo.scenario
    for name, v in (("shackle.D", 0.17), ("phase[2].omega", 7.5), ("bird.m[3]", 1.6), ("bird.size", 0.3)):
        case = set_value(d, name, v, base)
        s = scenario_from_dict(case, memo)
        assert s == scenario_from_dict(case), name
    s = scenario_from_dict(set_value(d, "phase[2].omega", 7.5, base), memo)
    assert s.phases[0] is base.phases[0] and s.phases[2] is not base.phases[2] and s.bird is base.bird
    with pytest.raises(InputError, match=r"phase\[2\].omega"):
        scenario_from_dict(set_value(d, "phase[2].omega", -1.0, base), memo)
    with pytest.raises(InputError, match=r"shackle.D"):
        scenario_from_dict(set_value(d, "shackle.D", "wide", base), memo)
    d2 = dict(d, phase=[*d["phase"][:2], {**d["phase"][2], "kind": "SF9"}])
    with pytest.raises(InputError, match=r"phase\[2\].kind"):
        scenario_from_dict(d2, memo)


def test_bird_size_passes_through_table_4_1():
    from bxopt.presets import PRESETS

    for s, name in ((0.0, "small"), (0.5, "medium"), (1.0, "large")):
        b = bird_of_size(s)
        assert b["m"] == pytest.approx(list(PRESETS[name].m), rel=1e-14)
        assert b["L"] == pytest.approx(list(PRESETS[name].L), rel=1e-14)
    with pytest.raises(InputError, match="bird.size"):
        bird_of_size(1.2)


def test_spec_errors_name_the_field(tmp_path):
    with pytest.raises(InputError, match="outputs"):
        parse_spec({"base": str(BASE), "method": "grid", "parameters": {"shackle.D": [0.17]}, "outputs": ["pk.x"]})
    with pytest.raises(InputError, match="parameters.shackle.D"):
        parse_spec({"base": str(BASE), "method": "lhs", "n": 3, "parameters": {"shackle.D": [0.17]}})
    with pytest.raises(InputError, match="n"):
        parse_spec({"base": str(BASE), "method": "mc", "parameters": {"shackle.D": {"low": 0.1, "high": 0.2}}})


def test_same_seed_same_cases_lhs_strata(tmp_path):
    spec = load_spec(_write(tmp_path, _spec_text(n=40)))
    a, b = cases(spec), cases(spec)
    assert a == b and len(set(a)) == 40
    import numpy as np

    u = (np.array([c[0] for c in a]) - 0.165) / 0.025          # one sample per stratum of each dimension
    assert sorted(np.floor(u * 40).astype(int).tolist()) == list(range(40))


def test_any_exception_is_recorded_and_the_others_finish(tmp_path, monkeypatch):
    """A bad input (a 1e-12 s phase), a solver failure (10 steps allowed) and an exception
    of any other kind (a ZeroDivisionError planted in simulate for one design) are each
    recorded with their message; the other cases finish."""
    import importlib

    sim = importlib.import_module("bxopt.simulate")     # the module (bxopt.simulate is also the function)
    real = sim.simulate

    def planted(sc, **kw):
        if sc.shackle.D == 0.2 and sc.solver.max_steps == 20000 and sc.phases[0].duration == 0.22:
            raise ZeroDivisionError("planted")
        return real(sc, **kw)

    monkeypatch.setattr(sim, "simulate", planted)
    text = textwrap.dedent(f"""
        base = "{BASE}"
        outputs = ["peak.F_toe"]
        [fixed]
        "solver.formulation" = "compiled"
        [parameters]
        "shackle.D" = [0.178, 0.2]
        "solver.max_steps" = [20000, 10]
        "phase[0].duration" = [1e-12, 0.22]
        """)
    r = sweep(_write(tmp_path, text), tmp_path / "o", workers=1, progress=False)
    rows = r.rows()
    assert [x["case"] for x in rows] == list(range(8))
    by = {(x["shackle.D"], x["solver.max_steps"], x["phase[0].duration"]): x for x in rows}
    ok = by[(0.178, 20000, 0.22)]
    assert ok["status"] == "ok" and ok["error"] == "" and ok["peak.F_toe"] > 0
    short = by[(0.178, 20000, 1e-12)]
    assert short["status"] == "invalid" and "phase[0].duration" in short["error"] and short["peak.F_toe"] is None
    steps = by[(0.178, 10, 0.22)]
    assert steps["status"] == "failed" and "failed" in steps["error"]
    boom = by[(0.2, 20000, 0.22)]
    assert boom["status"] == "error" and boom["error"].startswith("ZeroDivisionError: planted")
    assert r.counts == {s: sum(x["status"] == s for x in rows) for s in {x["status"] for x in rows}}


def test_default_chunks_hold_a_set_amount_of_work_and_keep_every_worker_fed():
    # 2.5 ms cases: the local pool's 0.08 s is 32 cases, a Dask task's 0.3 s is 120
    assert default_chunksize(2000, 2, 2.5e-3, remote=False) == round(CHUNK_S["local"] / 2.5e-3)
    assert default_chunksize(2000, 4, 2.5e-3, remote=True) == round(CHUNK_S["remote"] / 2.5e-3)
    assert default_chunksize(2000, 2, 2.0, remote=True) == 1                 # slow cases: one a chunk
    assert default_chunksize(100, 2, 1e-4, remote=False) == 100 // 8        # 4 chunks a worker at least
    assert default_chunksize(10 ** 6, 2, 1e-6, remote=True) == 256           # the cap
    assert default_chunksize(3, 4, 1e-3, remote=False) == 1
    assert default_chunksize(2000, 2, None, remote=False) == 32              # no timing: 32


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_worker_under_dasks_trim_threshold_keeps_its_heap_between_cases(tmp_path):
    # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: glibc then gave a case's
    # arrays back after each case and faulted them in again (~100 page faults a case); a
    # worker's chunk (batch.run_chunk) raises the threshold. Page faults of a fixed allocation pattern
    # are near deterministic: the bounds leave a factor of 2-4 to the measured 76 and 5.
    script = textwrap.dedent("""
        import resource, sys
        from functools import partial
        import bxopt.batch as batch
        from studies.bench.sweep_bench import spec_dict
        from bxopt.sweep import parse_spec, cases, evaluate
        real, batch.keep_worker_heap = batch.keep_worker_heap, lambda: False
        raw = spec_dict(70, 1e-6); cs = cases(parse_spec(raw)); ctx = {"key": "k", "raw": raw, "root": "."}
        tasks = list(enumerate(cs))
        batch.run_chunk(partial(evaluate, ctx), tasks[:10])
        def faults(part):
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            batch.run_chunk(partial(evaluate, ctx), part)
            return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / len(part)
        before = faults(tasks[10:30])
        batch.keep_worker_heap = real           # the worker's chunk calls it
        after = faults(tasks[40:70])
        print(before, real(), after)
    """)
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    before, changed, after = out.stdout.split()
    assert changed == "True"
    assert float(before) > 30 and float(after) < 12, out.stdout


def test_pool_and_in_process_rows_identical_and_refuse_overwrite(tmp_path):
    p = _write(tmp_path, _spec_text(n=24))
    a = sweep(p, tmp_path / "a", workers=1, progress=False)
    sweep(p, tmp_path / "b", workers=2, progress=False, chunksize=3)
    assert a.n_ok > 12
    assert (tmp_path / "a" / "rows.csv").read_bytes() == (tmp_path / "b" / "rows.csv").read_bytes()
    with pytest.raises(InputError, match="--force"):
        sweep(p, tmp_path / "a", workers=1, progress=False)
    c = sweep(p, tmp_path / "a", workers=1, progress=False, resume=True)       # nothing missing
    assert c.ran == 0 and len(read_rows(tmp_path / "a" / "rows.csv")) == 24
    for k, text in enumerate((_spec_text(n=25), _spec_text(n=24).replace('[fixed]', '[fixed]\n"shackle.R" = 0.3'))):
        other = _write(tmp_path, text, f"t{k}.toml")          # other cases; the same cases on another base
        with pytest.raises(InputError, match="different sweep"):
            sweep(other, tmp_path / "a", workers=1, progress=False, resume=True)


def test_dask_local_cluster_gives_the_pool_rows(tmp_path):
    distributed = pytest.importorskip("distributed")

    p = _write(tmp_path, _spec_text(n=12))
    sweep(p, tmp_path / "pool", workers=2, progress=False, chunksize=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        sweep(p, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False, chunksize=2)
    assert (tmp_path / "dask" / "rows.csv").read_bytes() == (tmp_path / "pool" / "rows.csv").read_bytes()


def _cli(args, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "bxopt", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, **kw)


def _rows_in(path):
    try:
        return max(0, path.read_text().count("\n") - 1)
    except OSError:
        return 0


def test_killed_twice_and_resumed_gives_the_uninterrupted_rows(tmp_path):
    p = _write(tmp_path, _spec_text(n=400))
    full = _cli(["sweep", str(p), "--out", str(tmp_path / "full"), "--workers", "2"])
    assert full.wait(120) == 0, full.stderr.read().decode()
    rows = tmp_path / "part" / "rows.csv"
    for stop_at, extra in ((40, []), (160, ["--resume"])):
        job = _cli(["sweep", str(p), "--out", str(tmp_path / "part"), "--workers", "2", *extra])
        t0 = time.monotonic()
        while _rows_in(rows) < stop_at and job.poll() is None and time.monotonic() - t0 < 120:
            time.sleep(0.005)
        assert job.poll() is None, "the sweep finished before it could be killed"
        os.killpg(job.pid, signal.SIGKILL)
        job.wait(30)
    n_killed = _rows_in(rows)
    assert 0 < n_killed < 400
    done = _cli(["sweep", str(p), "--out", str(tmp_path / "part"), "--resume", "--workers", "2"])
    out, err = done.communicate(timeout=120)
    assert done.returncode == 0, err.decode()
    assert (tmp_path / "part" / "rows.csv").read_bytes() == (tmp_path / "full" / "rows.csv").read_bytes()
    assert b"IDA" not in err                                       # no raw IDAS lines


def test_pool_works_from_a_script_without_main_guard(tmp_path):
    p = _write(tmp_path, _spec_text(n=16))
    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent(f"""
        from bxopt.sweep import sweep
        r = sweep({str(p)!r}, {str(tmp_path / 'o')!r}, workers=2, progress=False)
        print("rows", r.ran)
        """))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, timeout=120)
    assert res.returncode == 0, res.stderr.decode()
    assert b"rows 16" in res.stdout
    assert len(read_rows(tmp_path / "o" / "rows.csv")) == 16


def test_where_the_pool_spawns_an_unguarded_script_fails_at_once_and_writes_nothing_twice(tmp_path):
    """Where the platform has no fork (here forced: ``bxopt.batch.start_method`` returns
    "spawn"), an unguarded script's workers re-run it: each stops before touching a file
    and the calling sweep fails at once with GUARD_MESSAGE; the same call under a guard runs
    on the spawn pool. Measured before: the workers re-ran the whole sweep into the same
    directory (NUL bytes in rows.csv) and the caller died on the mangled rows."""
    from bxopt.batch import GUARD_MESSAGE

    p = _write(tmp_path, _spec_text(n=6))
    script = tmp_path / "unguarded_spawn.py"
    script.write_text(textwrap.dedent(f"""
        import bxopt.batch
        bxopt.batch.start_method = lambda: "spawn"
        from bxopt.sweep import sweep
        sweep({str(p)!r}, {str(tmp_path / 'o')!r}, workers=2, progress=False)
        """))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, timeout=120)
    assert res.returncode != 0
    assert res.stderr.decode().strip().splitlines()[-1] == f"RuntimeError: {GUARD_MESSAGE}"
    rows = tmp_path / "o" / "rows.csv"
    assert not rows.exists() or b"\x00" not in rows.read_bytes()
    guarded = script.read_text().replace("sweep(", "if __name__ == '__main__':\n    sweep(")
    script.write_text(guarded.replace("/o'", "/g'"))                      # the same call, guarded: it runs
    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, timeout=120)
    assert res.returncode == 0, res.stderr.decode()
    assert [r["status"] for r in read_rows(tmp_path / "g" / "rows.csv")] == ["ok"] * 6


def _maybe_die(task):
    """Dies (the whole worker process) on task 3 always, on task 5 only on its first try."""
    i, flag = task
    if i == 3 or (i == 5 and not Path(flag).exists()):
        if i == 5:
            Path(flag).write_text("died once")
        os._exit(1)
    return {"i": i, "pid": os.getpid()}


def test_a_dying_worker_is_retried_once_then_recorded(tmp_path):
    flag = str(tmp_path / "flag")
    recs = [r for chunk in map_tasks(_maybe_die, [(i, flag) for i in range(10)], workers=2, chunksize=2,
                                     died=lambda task, msg: {"i": task[0], "died": msg})
            for r in chunk]
    by = {r["i"]: r for r in recs}
    assert sorted(by) == list(range(10)) and len(recs) == 10          # none lost, none twice
    assert "died" in by[3] and "worker died twice" in by[3]["died"]
    assert "died" not in by[5] and all("died" not in by[i] for i in range(10) if i != 3)


def _die_or_die_once_late(task):
    """Task 0 kills its worker at once, always; task 1 waits, then kills its worker on its
    first run only (it is in flight when task 0's death breaks the pool)."""
    i, flag = task
    if i == 0:
        os._exit(1)
    time.sleep(1.0)
    if not Path(flag).exists():
        Path(flag).write_text("died once")
        os._exit(1)
    return {"i": i}


def test_a_task_lost_with_another_tasks_worker_is_not_blamed_for_it(tmp_path):
    """Task 1 is lost when task 0 breaks the pool, before its own first (fatal) run: it is
    then run alone, dies once, and its retry gives its record; task 0 is recorded dead."""
    flag = str(tmp_path / "flag")
    recs = [r for chunk in map_tasks(_die_or_die_once_late, [(0, flag), (1, flag)], workers=2, chunksize=1,
                                     died=lambda task, msg: {"i": task[0], "died": msg})
            for r in chunk]
    by = {r["i"]: r for r in recs}
    assert sorted(by) == [0, 1] and len(recs) == 2
    assert "worker died twice" in by[0]["died"]
    assert by[1] == {"i": 1} and Path(flag).exists()


def test_a_dying_dask_worker_is_retried_then_recorded(tmp_path):
    """The same on a Dask LocalCluster of worker processes (the path of ``--scheduler``): a
    task that kills its worker every time comes back as a recorded death (after Dask's own
    retry, allowed-failures = 1 here, and map_tasks' two alone runs), one that kills it once is
    re-run by Dask and gives its record; none is lost or doubled."""
    distributed = pytest.importorskip("distributed")
    import dask

    flag = str(tmp_path / "flag")
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ex = client.get_executor(pure=False)
        recs = [r for chunk in map_tasks(_maybe_die, [(i, flag) for i in range(10)], executor=ex, chunksize=2,
                                         died=lambda task, msg: {"i": task[0], "died": msg})
                for r in chunk]
    by = {r["i"]: r for r in recs}
    assert sorted(by) == list(range(10)) and len(recs) == 10
    assert "died" in by[3] and "worker died twice" in by[3]["died"]
    assert all("died" not in by[i] for i in range(10) if i != 3)


def test_parquet_copy_has_the_csv_rows(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    r = sweep(_write(tmp_path, _spec_text(n=6, extra="").replace('seed = 5', 'seed = 5\nformat = "parquet"')),
              tmp_path / "o", workers=1, progress=False)
    t = pq.read_table(tmp_path / "o" / "rows.parquet").to_pylist()
    rows = r.rows()
    assert [x["case"] for x in t] == [x["case"] for x in rows] == list(range(6))
    assert [x["peak.F_toe"] for x in t] == [x["peak.F_toe"] for x in rows]
    assert [x["status"] for x in t] == [x["status"] for x in rows]


def test_population_bird_gets_its_posture_and_plan_lengths():
    from bxopt.presets import PRESETS
    from bxopt.sweep import case_dict

    spec = parse_spec({"base": str(BASE), "method": "population", "n": 3, "seed": 1,
                       "population": {"size": {"dist": "uniform"}}})
    assert spec.names == ("bird.size",) and all(0 <= c[0] <= 1 for c in cases(spec))
    d = case_dict(spec, (1.0,))
    assert d["phase"][0]["initial"] == "rest" and d["bird"]["m"] == pytest.approx(list(PRESETS["large"].m))
    lg, md = PRESETS["large"].L, PRESETS["medium"].L
    assert d["phase"][1]["L_t"] == pytest.approx(0.1725 * sum(lg[:3]) / sum(md[:3]), rel=1e-14)
    assert d["phase"][1]["L_b"] == pytest.approx(0.0215 * lg[3] / md[3], rel=1e-14)
    ex = parse_spec({"base": str(BASE), "method": "population", "n": 2, "population": {
        "phi_deg_small": [10.0, 50.0, 50.0, 0.0], "phi_deg_large": [20.0, 60.0, 60.0, 10.0]}})
    d = case_dict(ex, (0.25,))
    assert d["phase"][0]["initial"]["phi_deg"] == pytest.approx([12.5, 52.5, 52.5, 2.5])
    assert d["joints"]["rest_deg"] == pytest.approx([12.5, 52.5, 52.5, 2.5])


def test_parquet_without_pyarrow_is_refused_before_any_case_runs(tmp_path, monkeypatch):
    import bxopt.sweep as sw

    monkeypatch.setattr(sw, "have_pyarrow", lambda: False)
    f = _write(tmp_path, _spec_text(n=6, extra="").replace('seed = 5', 'seed = 5\nformat = "parquet"'))
    with pytest.raises(InputError) as e:
        sweep(f, tmp_path / "o", workers=1, progress=False)
    assert e.value.field == "format" and "pyarrow" in str(e.value) and not (tmp_path / "o").exists()


def test_resuming_a_finished_sweep_says_there_is_nothing_to_run(tmp_path, capsys):
    from bxopt.cli import main

    f = _write(tmp_path, _spec_text(n=4, extra=""))
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "1", "--quiet"]) == 0
    before = (tmp_path / "o" / "rows.csv").read_bytes()
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "1", "--quiet", "--resume"]) == 0
    assert "nothing to run: all 4 cases are in" in capsys.readouterr().out
    assert (tmp_path / "o" / "rows.csv").read_bytes() == before


def test_ctrl_c_says_how_many_rows_are_kept_and_how_to_finish(tmp_path):
    """Ctrl-C (SIGINT to the command's process group) mid-sweep: exit 130, one line that
    counts the rows on disk and names --resume, which then gives the uninterrupted rows."""
    p = _write(tmp_path, _spec_text(n=400))
    full = _cli(["sweep", str(p), "--out", str(tmp_path / "full"), "--workers", "2"])
    assert full.wait(120) == 0, full.stderr.read().decode()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    job = subprocess.Popen([sys.executable, "-m", "bxopt", "sweep", str(p), "--out", str(tmp_path / "part"),
                            "--workers", "2", "--quiet"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    rows = tmp_path / "part" / "rows.csv"
    t0 = time.monotonic()
    while _rows_in(rows) < 40 and job.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.005)
    assert job.poll() is None, "the sweep finished before it could be interrupted"
    os.killpg(job.pid, signal.SIGINT)
    _, err = job.communicate(timeout=60)
    kept = _rows_in(rows)
    assert job.returncode == 130 and 0 < kept < 400
    assert f"interrupted: {kept} of 400 cases are in {rows}" in err.decode() and "--resume" in err.decode()
    done = _cli(["sweep", str(p), "--out", str(tmp_path / "part"), "--resume", "--workers", "2"])
    assert done.wait(120) == 0
    assert rows.read_bytes() == (tmp_path / "full" / "rows.csv").read_bytes()
