"""Many runs of one kind: a map of ``simulate`` over scenarios on a local pool.

Each worker process builds each model once (the build cache is per process) and then
only packs parameters and calls the same integrators. Results are reduced to a small
record per run (status, peaks, residuals, events) and streamed to a JSON-lines file, so
memory stays flat in the number of runs; a failing run is recorded and the batch goes on.
The executor is injected: ``workers=1`` runs in this process, ``workers>1`` uses a
``multiprocessing`` pool, and any ``concurrent.futures.Executor`` (for example a Dask
``Client``'s ``get_executor()``) can be passed as ``executor``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError, SolverError
from .params import Scenario


def summarize(tr) -> dict:
    """The default per-run record: status, peaks, residuals, events, solver cost."""
    return {"status": tr.status, "message": tr.message, "peaks": tr.peaks(), "residuals": tr.residuals(),
            "events": [{k: e[k] for k in ("kind", "t") if k in e} for e in tr.events],
            "nsteps": sum(int(p.stats.get("nsteps", 0)) for p in tr.phases)}


def run_one(job: tuple[int, Scenario], reduce: Callable = summarize) -> dict:
    """Simulate one scenario; never raises: failures become records."""
    from .simulate import simulate

    i, sc = job
    t0 = time.perf_counter()
    try:
        rec = reduce(simulate(sc))
    except SolverError as e:
        rec = {"status": "failed", "message": str(e)}
    except InputError as e:
        rec = {"status": "invalid", "message": str(e)}
    rec["index"] = i
    rec["wall_s"] = time.perf_counter() - t0
    return rec


@dataclass
class BatchResult:
    """Records of a batch (or only counts, when streamed to ``path``), with timings."""

    n: int
    n_ok: int
    wall_s: float
    records: list[dict] = field(default_factory=list)
    path: Path | None = None

    @property
    def runs_per_s(self) -> float:
        return self.n / self.wall_s if self.wall_s > 0 else float("inf")


def run_batch(scenarios: Iterable[Scenario], *, workers: int = 1, executor=None, out: str | Path | None = None,
              reduce: Callable = summarize, chunksize: int = 8,
              progress: Callable[[int], None] | None = None) -> BatchResult:
    """Simulate every scenario; keep records in memory or stream them to ``out`` (JSONL)."""
    jobs = enumerate(scenarios)
    t0 = time.perf_counter()
    path = Path(out) if out is not None else None
    fh = path.open("w") if path is not None else None
    records: list[dict] = []
    n = n_ok = 0
    try:
        for rec in _map(jobs, workers, executor, reduce, chunksize):
            n += 1
            n_ok += rec["status"] == "ok"
            if fh is not None:
                fh.write(json.dumps(rec, default=float) + "\n")
            else:
                records.append(rec)
            if progress is not None:
                progress(n)
    finally:
        if fh is not None:
            fh.close()
    return BatchResult(n=n, n_ok=n_ok, wall_s=time.perf_counter() - t0, records=records, path=path)


def _map(jobs, workers, executor, reduce, chunksize) -> Iterator[dict]:
    from functools import partial

    fn = partial(run_one, reduce=reduce)
    if executor is not None:
        try:
            it = executor.map(fn, jobs, chunksize=chunksize)
        except TypeError:                   # an executor whose map takes no chunksize
            it = executor.map(fn, jobs)
        yield from it
    elif workers <= 1:
        for job in jobs:
            yield fn(job)
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            yield from pool.imap(fn, jobs, chunksize=chunksize)
