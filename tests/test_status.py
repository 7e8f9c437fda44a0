"""Run status shared by both backends, the one table of failure reasons, Trajectory built once."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace

import pytest
from problems import f1_rigid

import bxopt
from bxopt.backends import compiled as engine
from bxopt.errors import COMPILED_REASONS, SUNDIALS_REASONS, Status, compiled_reason, sundials_reason


def test_status_values_are_the_recorded_strings():
    assert Status.OK == "ok" and Status.SOLVER_FAILURE == "failed" and Status.INPUT_ERROR == "invalid"
    assert json.dumps({"s": Status.EVENT_LIMIT}) == '{"s": "event_limit"}'
    for s in Status:
        assert s.text and "\n" not in s.text


def test_failure_reasons_one_table():
    assert sundials_reason("... IDA_CONV_FAIL ...", "IDAS") == (SUNDIALS_REASONS["IDA_CONV_FAIL"], True)
    assert sundials_reason("CVode returned CV_TOO_MUCH_WORK", "CVODES")[0] == SUNDIALS_REASONS["CV_TOO_MUCH_WORK"]
    assert sundials_reason("CV_TOO_MUCH_WORK", "IDAS")[1] is False          # a flag of the other solver
    assert sundials_reason("", "IDAS") == ("unknown IDAS failure", False)
    assert compiled_reason(-11) == COMPILED_REASONS[-11] and compiled_reason(-99) == "code -99"


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_solver_failure_status_on_both_backends(formulation):
    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    sc = f1_rigid()
    sc = replace(sc, solver=replace(sc.solver, formulation=formulation, max_steps=10, reltol=1e-10, abstol=1e-12))
    with pytest.raises(bxopt.SolverError) as e:
        bxopt.simulate(sc)
    part = e.value.partial
    assert part.status is Status.SOLVER_FAILURE and not part.ok and "F1" in part.message
    assert part.events == [ev for ev in part.events if ev["t"] <= part.t[-1] + 1e-12]


def test_trajectory_is_built_once():
    tr = bxopt.simulate(f1_rigid())
    assert tr.status is Status.OK and tr.events and "head_X" in tr.channels
    with pytest.raises(dataclasses.FrozenInstanceError):
        tr.status = Status.SOLVER_FAILURE
    one = tr.select("F1")
    assert one.events == tr.events and one.status is Status.OK
