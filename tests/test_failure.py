"""A solver failure names the phase, the time and what to try, and keeps the partial run."""

import pytest
from problems import f1_then_sf2b

import bxopt
from bxopt import SolverError
from bxopt.cli import main


def test_idas_failure_keeps_partial_trajectory():
    # 10 steps per output interval cannot resolve the finger pulse at reltol 1e-12
    s = f1_then_sf2b(reltol=1e-12, abstol=1e-14, max_steps=10)
    with pytest.raises(SolverError) as ei:
        bxopt.simulate(s)
    e = ei.value
    assert e.phase == "F1"
    assert "Try:" in str(e) and "max_steps" in str(e)
    assert e.partial is not None and e.partial.status == "failed"
    assert 0.0 <= e.partial.t[-1] <= 0.22
    assert e.t == pytest.approx(e.partial.t[-1], abs=0.22 / 16 + 1e-9)


def test_cli_writes_partial_and_exits_3(tmp_path, capsys):
    toml = (tmp_path / "s.toml")
    from problems import F1_TOML

    toml.write_text(F1_TOML.read_text().replace("output_dt = 0.001", "output_dt = 0.01\nmax_steps = 10")
                    .replace("reltol = 1e-8", "reltol = 1e-12").replace("abstol = 1e-10", "abstol = 1e-14"))
    code = main(["simulate", str(toml), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert code == 3
    assert "phase F1 failed" in err
    assert (tmp_path / "o" / "trajectory.csv").exists()


def test_the_command_line_freezes_the_collector_only_when_the_process_ends_after_it(tmp_path, monkeypatch):
    """``main()`` (the process's own command line: ``bxopt``, ``python -m bxopt``) moves the
    objects to the collector's permanent generation on its way out (the exit's collections
    skip them); ``main(argv)`` in a caller's process leaves its collector alone."""
    import gc
    import sys

    toml = tmp_path / "s.toml"
    from problems import F1_TOML

    toml.write_text(F1_TOML.read_text().replace("output_dt = 0.001", "output_dt = 0.01"))
    gc.unfreeze()
    try:
        assert main(["simulate", str(toml), "--out", str(tmp_path / "a"), "--no-plots", "--quiet"]) == 0
        assert gc.get_freeze_count() == 0
        monkeypatch.setattr(sys, "argv", ["bxopt", "simulate", str(toml), "--out", str(tmp_path / "b"), "--no-plots",
                                          "--quiet"])
        assert main() == 0
        assert gc.get_freeze_count() > 0
        assert (tmp_path / "b" / "trajectory.csv").read_bytes() == (tmp_path / "a" / "trajectory.csv").read_bytes()
    finally:
        gc.unfreeze()
