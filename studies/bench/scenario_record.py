"""Record (or compare) the events and force peaks of every shipped scenario on both backends.

    python -m studies.bench.scenario_record record OUT.json
    python -m studies.bench.scenario_record compare BEFORE.json AFTER.json

A refactor check, not a test: ``record`` runs each ``studies/scenarios/*.toml`` with
``solver.formulation = "dae"`` and ``"compiled"`` and writes the event list (kind, phase,
time) and the peaks (value, time) of ``Trajectory.peaks``; ``compare`` prints, per backend,
the largest event-time difference (s) and the largest relative peak difference, and
exits 1 when an event list differs in length or kind, an event time by more than 1e-9 s,
or a peak by more than 1e-9 relative.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from bxopt.config import load_scenario
from bxopt.errors import InputError, SolverError
from bxopt.simulate import simulate

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
BACKENDS = ("dae", "compiled")
EVENT_TOL_S = 1e-9
PEAK_TOL_REL = 1e-9


def record_one(path: Path, formulation: str) -> dict:
    sc = load_scenario(path)
    sc = replace(sc, solver=replace(sc.solver, formulation=formulation))
    try:
        tr = simulate(sc)
        status = "ok"
    except SolverError as e:
        tr = e.partial
        status = "failed"
    except InputError as e:     # e.g. printed velocities on the compiled engine: recorded as such
        return {"status": f"input error: {e}", "events": [], "peaks": {}}
    events = [[e["kind"], e.get("phase"), float(e["t"])] for e in (tr.events if tr is not None else [])]
    peaks = {k: [v["value"], v["t"]] for k, v in tr.peaks().items()} if tr is not None and len(tr) else {}
    return {"status": status, "events": events, "peaks": peaks}


def record(out: Path) -> None:
    res = {}
    for path in sorted(SCENARIOS.glob("*.toml")):
        for f in BACKENDS:
            res[f"{path.stem}:{f}"] = record_one(path, f)
            print(path.stem, f, res[f"{path.stem}:{f}"]["status"], len(res[f"{path.stem}:{f}"]["events"]),
                  flush=True)
    out.write_text(json.dumps(res, indent=1))


def compare(a_path: Path, b_path: Path) -> int:
    a, b = json.loads(a_path.read_text()), json.loads(b_path.read_text())
    worst = {f: [0.0, 0.0] for f in BACKENDS}
    bad = []
    for key in sorted(a):
        ra, rb = a[key], b.get(key)
        f = key.split(":")[1]
        if rb is None or ra["status"] != rb["status"] or len(ra["events"]) != len(rb["events"]):
            bad.append(f"{key}: status/event count {ra['status']}/{len(ra['events'])} -> "
                       f"{rb and rb['status']}/{rb and len(rb['events'])}")
            continue
        for ea, eb in zip(ra["events"], rb["events"]):
            if ea[:2] != eb[:2]:
                bad.append(f"{key}: event {ea} -> {eb}")
            worst[f][0] = max(worst[f][0], abs(ea[2] - eb[2]))
        for n, (va, _) in ra["peaks"].items():
            vb = rb["peaks"][n][0]
            worst[f][1] = max(worst[f][1], abs(va - vb) / max(abs(va), 1e-300))
    for f, (dt, dp) in worst.items():
        print(f"{f:9s} max |event time difference| = {dt:.3e} s   max relative peak difference = {dp:.3e}")
        if dt > EVENT_TOL_S or dp > PEAK_TOL_REL:
            bad.append(f"{f}: beyond tolerance")
    for m in bad:
        print("DIFFERS:", m)
    return 1 if bad else 0


if __name__ == "__main__":
    if sys.argv[1] == "record":
        record(Path(sys.argv[2]))
    else:
        sys.exit(compare(Path(sys.argv[2]), Path(sys.argv[3])))
