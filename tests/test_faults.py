"""Faults: the output directory (checked before any run, atomic files, stale files,
the exit-3 path), the compiled cache (truncated, empty, random or foreign library;
garbage, empty or edited sidecar; a compiler that fails silently) and interruption
(Ctrl-C in and out of process, SIGTERM, SIGKILL at any moment)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from problems import F1_TOML

from bxopt.backends import compiled as engine
from bxopt.backends import idas
from bxopt.cli import EXIT_INTERRUPTED, main
from bxopt.results import Trajectory

ROOT = Path(__file__).resolve().parents[1]
sim = sys.modules["bxopt.simulate"]            # the module (bxopt.simulate is also the function)
THREE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"


def _cli(*args) -> int:
    return main(["simulate", *map(str, args), "--no-plots", "--quiet"])


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _csv_rows(out: Path) -> int:
    return len((out / "trajectory.csv").read_text().splitlines()) - 1


def _one_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("bxopt: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --------------------------------------------------------------------------- output directory


def _no_simulation(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("simulated although --out is bad")
    monkeypatch.setattr(sim, "_simulate", boom)


def test_out_is_an_existing_file(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    f = tmp_path / "afile"
    f.write_text("x")
    assert _cli(F1_TOML, "--out", f) == 2
    assert "--out" in _one_error(capsys.readouterr().err)
    assert f.read_text() == "x"


def test_out_parent_is_a_file(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    f = tmp_path / "afile"
    f.write_text("x")
    assert _cli(F1_TOML, "--out", f / "sub" / "run") == 2
    assert "is a file" in _one_error(capsys.readouterr().err)


def test_out_not_writable(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    if os.geteuid() == 0:                    # root writes anywhere: a directory /proc refuses
        target = Path("/proc/bxopt-test-out/run")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "run"
    assert _cli(F1_TOML, "--out", target) == 2
    assert "cannot write" in _one_error(capsys.readouterr().err)


def test_stale_files_removed_others_kept(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    for n in ("energy.png", "motion.gif", "old_extra.png", "notes.txt", ".trajectory.csv.999.tmp"):
        (out / n).write_text("old")
    (out / ".bxopt-files").write_text("old_extra.png\n")
    assert _cli(F1_TOML, "--out", out) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"trajectory.csv", "summary.json", ".bxopt-files", "notes.txt"}
    assert _summary(out)["status"] == "ok" and _csv_rows(out) == _summary(out)["samples"]
    assert (out / ".bxopt-files").read_text().split() == ["trajectory.csv", "summary.json"]


def test_failed_write_leaves_no_partial_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"

    def half(self, path):
        path.write_text("t [s],phase\n0,")
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Trajectory, "_csv", half)
    assert _cli(F1_TOML, "--out", out) == 2
    assert "No space left" in _one_error(capsys.readouterr().err)
    assert sorted(p.name for p in out.iterdir()) == [".bxopt-files", "summary.json"]
    assert _summary(out)["status"] == "incomplete"


def test_exit3_shows_solver_message_and_writes_partial(tmp_path, capsys):
    toml = tmp_path / "s.toml"        # 10 steps per output interval cannot resolve the pulse at reltol 1e-12
    toml.write_text(F1_TOML.read_text().replace("output_dt = 0.001", "output_dt = 0.01\nmax_steps = 10")
                    .replace("reltol = 1e-8", "reltol = 1e-12").replace("abstol = 1e-10", "abstol = 1e-14"))
    out = tmp_path / "o"
    assert _cli(toml, "--out", out) == 3
    err = capsys.readouterr().err
    line = _one_error(err)
    assert "phase F1 failed" in line and "Try:" in line
    assert "At t =" not in err                           # SUNDIALS's own lines went to the log
    assert _summary(out)["status"] == "failed" and (out / "trajectory.csv").exists()


# --------------------------------------------------------------------------- compiled cache


def _clear_engine_caches():
    engine.compiled.cache_clear()
    engine._loaded.cache_clear()
    engine.util.cache_clear()
    engine._LOADED.clear()
    engine._PREPARED.clear()
    engine.phase_setup.cache_clear()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    if engine.compiler() is None:
        pytest.skip("no C compiler")
    d = tmp_path / "cache"
    monkeypatch.setenv("BXOPT_CACHE_DIR", str(d))
    _clear_engine_caches()
    yield d
    _clear_engine_caches()


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """A cache holding the free and slide libraries, built once (loaded in this process
    from its own path only: a copy elsewhere is a library the process has not mapped)."""
    if engine.compiler() is None:
        pytest.skip("no C compiler")
    d = tmp_path_factory.mktemp("template-cache")
    old = os.environ.get("BXOPT_CACHE_DIR")
    os.environ["BXOPT_CACHE_DIR"] = str(d)
    _clear_engine_caches()
    try:
        free = engine.compiled(_spec("free"))
        x0 = free.init([0.26, 1.0, 0.96, 0.085], [0.0] * 4, _p(free))
    finally:
        os.environ["BXOPT_CACHE_DIR"] = old or ""
        if old is None:
            del os.environ["BXOPT_CACHE_DIR"]
        _clear_engine_caches()
    return d, x0


def _spec(mode="free"):
    from bxopt.model.side import ModelSpec
    return ModelSpec(joint_law="linear", mode=mode)


def _corrupt(path: Path, how: str, other: Path | None = None) -> None:
    side = path.with_suffix(".json")
    if how == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    elif how == "zero-length":
        path.write_bytes(b"")
    elif how == "random":
        path.write_bytes(os.urandom(path.stat().st_size))
    elif how == "foreign library":
        path.write_bytes(other.read_bytes())
        side.write_text(other.with_suffix(".json").read_text())
    elif how == "garbage sidecar":
        side.write_text("{not json")
    elif how == "empty sidecar":
        side.write_text("")
    elif how == "edited sidecar":
        d = json.loads(side.read_text())
        d["meta"]["nch"] = 3
        side.write_text(json.dumps(d))


CORRUPTIONS = ("truncated", "zero-length", "random", "foreign library", "garbage sidecar", "empty sidecar",
               "edited sidecar")
#: The corruptions rebuilt in full here (each rebuild compiles for seconds); the others
#: check the verdict that triggers the same rebuild.
REBUILT = ("truncated", "foreign library", "edited sidecar")


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_cache_corruption_detected_and_rebuilt(cache, template, how, capsys):
    import shutil

    src, x0 = template
    shutil.copytree(src, cache)
    if how == "foreign library":                     # another mode's library under this name
        engine.prepare([_spec("slide")])
    free = engine._path(_spec("free"))
    _corrupt(free, how, engine._path(_spec("slide")))
    meta, why = engine.check_entry(free, _spec("free"), engine.spec_key(_spec("free")))
    assert meta is None and why != "missing"
    capsys.readouterr()
    if how not in REBUILT:                   # the verdict that makes compiled() rebuild, said in one line
        assert not engine._cached(_spec("free"))
        assert capsys.readouterr().err.count("rebuilding it") == 1
        return
    cm = engine.compiled(_spec("free"))                  # rebuilt, saying so in one line
    err = capsys.readouterr().err
    assert err.count("rebuilding it") == 1, err
    assert cm.identity == engine.spec_key(_spec("free"))
    assert engine.check_entry(cm.path, _spec("free"), cm.identity)[0] is not None
    assert (cm.init([0.26, 1.0, 0.96, 0.085], [0.0] * 4, _p(cm)) == x0).all()


def _p(cm):
    import numpy as np
    return np.linspace(0.1, 1.0, len(cm.names))


def test_truncated_library_in_a_fresh_process_rebuilds_not_sigbus(cache):
    env = dict(os.environ, BXOPT_CACHE_DIR=str(cache))
    cmd = [sys.executable, "-m", "bxopt", "simulate", str(F1_TOML), "--formulation", "compiled", "--no-plots",
           "--out"]
    r0 = subprocess.run(cmd + [str(cache.parent / "o0")], capture_output=True, text=True, env=env, timeout=300)
    assert r0.returncode == 0, r0.stderr
    lib = engine._path(_spec("free"))
    lib.write_bytes(lib.read_bytes()[:2000])
    r1 = subprocess.run(cmd + [str(cache.parent / "o1")], capture_output=True, text=True, env=env, timeout=300)
    assert r1.returncode == 0, r1.stderr
    assert r1.stderr.count("rebuilding it") == 1 and "Traceback" not in r1.stderr
    assert r1.stdout.splitlines()[0] == r0.stdout.splitlines()[0]     # the same peak line


def test_failing_compiler_is_named(cache, monkeypatch, capsys):
    monkeypatch.setenv("CC", "false")
    assert _cli(F1_TOML, "--formulation", "compiled", "--out", cache.parent / "o") == 2
    line = _one_error(capsys.readouterr().err)
    assert "'false' exited with status 1" in line
    assert line.count("solver.formulation") == 1


def test_no_compiler_message_has_one_prefix(cache, monkeypatch, capsys):
    monkeypatch.setattr(engine, "compiler", lambda: None)
    assert _cli(F1_TOML, "--formulation", "compiled", "--out", cache.parent / "o") == 2
    line = _one_error(capsys.readouterr().err)
    assert line.count("solver.formulation") == 1 and "C compiler" in line


def _asks_for_compiled_dae(tmp_path: Path) -> Path:
    f = tmp_path / "cdae.toml"
    text = F1_TOML.read_text()
    assert "[solver]" in text
    f.write_text(text.replace("[solver]", "[solver]\ncompiled_dae = true", 1))
    return f


def test_compiled_dae_failing_compiler_is_named(cache, monkeypatch, capsys, tmp_path):
    """solver.compiled_dae with a compiler that fails: exit 2, one line naming the field, the
    compiler's failure and the generated file (not a traceback)."""
    monkeypatch.setenv("CC", "false")
    assert _cli(_asks_for_compiled_dae(tmp_path), "--out", cache.parent / "o") == 2
    line = _one_error(capsys.readouterr().err)
    assert line.count("solver.compiled_dae") == 1 and "'false' exited with status 1" in line
    assert "bxdae_" in line and "set it to false" in line


def test_compiled_dae_without_compiler_is_named(cache, monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(engine, "compiler", lambda: None)
    assert _cli(_asks_for_compiled_dae(tmp_path), "--out", cache.parent / "o") == 2
    line = _one_error(capsys.readouterr().err)
    assert line.count("solver.compiled_dae") == 1 and "C compiler" in line


# --------------------------------------------------------------------------- interruption


def _long_f1(tmp_path: Path, duration: float = 3.0) -> Path:
    """F-1 then a long F-1 continuing from it (2 phases: the first ends quickly)."""
    text = F1_TOML.read_text().replace("duration = 0.22 ", "duration = 0.05 ")
    text += f'\n[[phase]]\nkind = "F1"\nname = "long"\nduration = {duration}\n'
    f = tmp_path / "long.toml"
    f.write_text(text)
    return f


def test_ctrl_c_in_process_writes_partial(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(idas, "CHUNK_SAMPLES", 200)
    calls = {"n": 0}
    real = idas.integrate

    def integrate(*a, **k):
        calls["n"] += 1
        if calls["n"] == 4:                      # in the long phase's third chunk
            raise KeyboardInterrupt
        return real(*a, **k)
    monkeypatch.setattr(idas, "integrate", integrate)
    out = tmp_path / "o"
    assert _cli(_long_f1(tmp_path), "--out", out) == EXIT_INTERRUPTED
    line = _one_error(capsys.readouterr().err)
    assert "stopped" in line and "Ctrl-C" in line
    s = _summary(out)
    assert s["status"] == "incomplete" and "interrupted" in s["message"]
    assert _csv_rows(out) == s["samples"]
    assert 0.05 + 0.3 < s["t_end"] < 3.05            # the first phase and two chunks of the long one


def test_wall_limit_stops_with_status_incomplete(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(F1_TOML.read_text() + "max_wall_s = 1e-9\n")
    out = tmp_path / "o"
    assert _cli(f, "--out", out) == 3
    assert "max_wall_s" in _one_error(capsys.readouterr().err)
    assert _summary(out)["status"] == "incomplete"


def _start(toml: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "bxopt", "simulate", str(toml), "--out", str(out), "--no-plots"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _after_first_phase(pr: subprocess.Popen) -> None:
    for line in pr.stderr:
        if line.startswith("phase F1:"):
            return
    raise AssertionError("the run ended before its first phase")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_writes_partial_trajectory(tmp_path, sig):
    out = tmp_path / "o"
    pr = _start(_long_f1(tmp_path, 100.0), out)
    _after_first_phase(pr)
    pr.send_signal(sig)
    _, err = pr.communicate(timeout=300)
    assert pr.returncode == EXIT_INTERRUPTED, err
    assert "Traceback" not in err
    s = _summary(out)
    assert s["status"] == "incomplete"
    assert _csv_rows(out) == s["samples"] and s["t_end"] >= 0.05


@pytest.mark.parametrize("delay", [0.0, 1.0, 3.0])
def test_sigkill_leaves_complete_or_marked_incomplete(tmp_path, delay):
    """Killed after its first phase plus ``delay`` (integrating, writing, or done): the
    directory holds a complete result or one whose summary says "incomplete"."""
    out = tmp_path / "o"
    pr = _start(_long_f1(tmp_path, 4.0), out)
    _after_first_phase(pr)
    time.sleep(delay)
    pr.kill()
    pr.communicate(timeout=60)
    s = _summary(out)
    assert s["status"] in ("ok", "incomplete")
    if s["status"] == "ok":
        assert _csv_rows(out) == s["samples"]
    elif (out / "trajectory.csv").exists():       # only ever a complete file under the real name
        assert _csv_rows(out) > 0
