"""Many runs of one kind: a map of one pure function over tasks, on a pool, nothing lost.

``map_tasks(fn, tasks)`` is the one engine behind ``run_batch`` (scenarios -> records,
JSON lines) and ``bxopt.sweep`` (design values -> rows). ``fn`` turns one task into one
record and never raises (``guarded`` wraps a function so that any exception becomes a
record with its type and message). Tasks travel in chunks; records come back per chunk
in completion order. Where they run:

* ``workers <= 1`` and no executor: in this process.
* ``workers > 1``: a local ``ProcessPoolExecutor`` on a *fork* context (POSIX), so it
  works from a script without an ``if __name__ == "__main__":`` guard (spawn would re-run
  the script in every worker). Where fork is missing, spawn is used: a spawn worker that
  re-runs an unguarded script stops before it touches any file (``refuse_spawned_rerun``),
  and the pool, which probes its workers at start-up, fails at once with
  :data:`GUARD_MESSAGE`.
* ``executor``: any ``concurrent.futures``-like executor with ``submit`` (for example a
  Dask ``Client.get_executor()``, see ``bxopt.sweep.dask_executor``).

Each worker process keeps simulate's per-process caches (built models, loaded compiled
engines), so a model is built once per worker and reused for every task it gets.

A chunk whose future fails (a worker died: ``BrokenProcessPool``, Dask's ``KilledWorker``)
does not lose its tasks: once the chunks in flight have drained, each of its tasks is
run again alone (so a task that kills its worker is known), twice at most: a task that was
only lost with another's worker has its own first run alone, and one that kills its
worker alone is retried once; a task whose worker dies in both alone runs becomes the
record ``died(task, message)``.
"""

from __future__ import annotations

import functools
import json
import math
import multiprocessing as mp
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError, SolverError
from .params import Scenario

GUARD_MESSAGE = ("bxopt.batch: this platform has no fork start method, and the pool's spawn workers re-run the "
                 "calling script: put the call under `if __name__ == \"__main__\":` or use workers=1")


def one_line(msg: str, limit: int = 500) -> str:
    """A message as one line (rows and records stay one line each), at most ``limit`` chars."""
    s = " | ".join(x.strip() for x in str(msg).splitlines() if x.strip())
    return s if len(s) <= limit else s[:limit - 3] + "..."


def error_record(e: BaseException) -> dict:
    """Status and message of an exception raised by a task: ``failed`` (SolverError),
    ``invalid`` (InputError) or ``error`` (anything else, with its type and place)."""
    if isinstance(e, SolverError):
        return {"status": "failed", "message": one_line(str(e))}
    if isinstance(e, InputError):
        return {"status": "invalid", "message": one_line(str(e))}
    tb = traceback.extract_tb(e.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return {"status": "error", "message": one_line(f"{type(e).__name__}: {e}{where}")}


def summarize(tr) -> dict:
    """The default per-run record: status, peaks, residuals, events, solver cost."""
    return {"status": tr.status, "message": tr.message, "peaks": tr.peaks(), "residuals": tr.residuals(),
            "events": [{k: e[k] for k in ("kind", "t") if k in e} for e in tr.events],
            "nsteps": sum(int(p.stats.get("nsteps", 0)) for p in tr.phases)}


#: ``simulate`` is not thread-safe: threads of one process gave wrong results (the
#: per-process caches of built models and compiled set-ups are shared), so runs in threads
#: of one process (a Dask worker with several threads) take turns. Run Dask workers as
#: processes with one thread each (``dask worker --nworkers N --nthreads 1``).
SIMULATE_LOCK = threading.Lock()


def run_one(job: tuple[int, Scenario], reduce: Callable = summarize) -> dict:
    """Simulate one scenario; never raises: any exception becomes the record's status and
    message. SUNDIALS's own lines are kept off stderr."""
    from .backends.idas import quiet_stderr
    from .simulate import simulate

    i, sc = job
    t0 = time.perf_counter()
    try:
        with SIMULATE_LOCK, quiet_stderr():
            rec = reduce(simulate(sc))
    except Exception as e:  # noqa: BLE001 - a batch records every failure and goes on
        rec = error_record(e)
    rec["index"] = i
    rec["wall_s"] = time.perf_counter() - t0
    return rec


#: In a worker whose environment set a lower trim threshold (``MALLOC_TRIM_THRESHOLD_``:
#: Dask's nanny sets 65536): the free heap glibc keeps at its top, and the size from which it
#: maps blocks of their own, bytes (that variable also fixes the latter at 128 KB).
WORKER_TRIM_BYTES = 16 << 20
WORKER_MMAP_BYTES = 4 << 20


@functools.lru_cache(maxsize=1)
def keep_worker_heap() -> bool:
    """Keep a worker's heap between cases where its environment set a low glibc trim
    threshold (once per process; True if changed): the trim threshold raised to
    WORKER_TRIM_BYTES, blocks below WORKER_MMAP_BYTES from the heap. Under Dask's 64 KB a
    case's arrays went back to the system after each case and came back as fresh pages
    (~108 page faults a case on the Table 4-2 cycle, measured; none after this). Without
    that variable, or off Linux, nothing is changed."""
    import ctypes
    import os

    v = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    try:
        if v is None or int(v) >= WORKER_TRIM_BYTES or not sys.platform.startswith("linux"):
            return False
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(-1, WORKER_TRIM_BYTES)) and bool(libc.mallopt(-3, WORKER_MMAP_BYTES))
    except (ValueError, OSError, AttributeError):        # M_TRIM_THRESHOLD -1, M_MMAP_THRESHOLD -3
        return False


def run_chunk(fn: Callable, chunk: list) -> list:
    """``fn`` over a chunk of tasks (the unit sent to a worker; its heap kept between them,
    ``keep_worker_heap``)."""
    keep_worker_heap()
    return [fn(t) for t in chunk]


# ---------------------------------------------------------------------------- pools
def start_method() -> str:
    """The start method of the local pool: fork where the platform has it, else spawn."""
    return "fork" if "fork" in mp.get_all_start_methods() else "spawn"


def refuse_spawned_rerun() -> None:
    """Raise GUARD_MESSAGE in a spawn worker that is re-running an unguarded calling script
    (its main module is then ``__mp_main__``): before any file is touched, so that the
    worker cannot write into the outputs of the run that started it."""
    if getattr(sys.modules.get("__main__"), "__name__", None) == "__mp_main__":
        raise RuntimeError(GUARD_MESSAGE)


def _probe() -> int:
    return 1


class LocalPool:
    """A ``ProcessPoolExecutor`` on the fork context (see the module docstring) that can be
    restarted after a worker died."""

    def __init__(self, workers: int, initializer: Callable | None = None, initargs: tuple = ()) -> None:
        refuse_spawned_rerun()
        self.workers, self.initializer, self.initargs = workers, initializer, initargs
        self.ex = self._new()
        if start_method() == "spawn":          # a pool whose workers die at start-up: say why, at once
            try:
                self.ex.submit(_probe).result()
            except Exception:  # noqa: BLE001 - BrokenProcessPool: the workers re-ran an unguarded script
                self.ex.shutdown(wait=False, cancel_futures=True)
                raise RuntimeError(GUARD_MESSAGE) from None

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(self.workers, mp_context=mp.get_context(start_method()),
                                   initializer=self.initializer, initargs=self.initargs)

    def submit(self, fn, *args):
        return self.ex.submit(fn, *args)

    def restart(self) -> None:
        self.ex.shutdown(wait=False, cancel_futures=True)
        self.ex = self._new()

    def shutdown(self) -> None:
        self.ex.shutdown(wait=True, cancel_futures=True)


class _Inline:
    """Runs a chunk when its result is asked for (workers = 1: this process)."""

    class _Done:
        def __init__(self, fn, args):
            self.fn, self.args = fn, args

        def result(self):
            return self.fn(*self.args)

    def submit(self, fn, *args):
        return self._Done(fn, args)


def default_workers() -> int:
    """All cores of this machine (the CPUs this process may run on)."""
    try:
        import os

        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        import os

        return max(1, os.cpu_count() or 1)


def map_tasks(fn: Callable, tasks: Iterable, *, workers: int = 1, executor=None, chunksize: int = 8,
              died: Callable[[object, str], dict] | None = None, initializer: Callable | None = None,
              initargs: tuple = ()) -> Iterator[list]:
    """Yield the records of ``fn`` over ``tasks``, one list per finished chunk, in
    completion order. ``fn`` must not raise (see ``guarded``); a chunk lost with its
    worker is run again task by task, each alone (twice at most), then each task whose
    worker died both times gives ``died(task, msg)``."""
    chunksize = max(1, int(chunksize))
    it = iter(tasks)
    if executor is None and workers <= 1:
        while chunk := _take(it, chunksize):
            yield run_chunk(fn, chunk)
        return
    own = executor is None
    pool = LocalPool(workers, initializer, initargs) if own else executor
    inflight = 2 * (workers if own else max(1, _n_workers(executor)))
    pending: dict = {}
    suspects: deque = deque()
    alone_once: dict[int, object] = {}      # suspects whose worker died once with them alone (kept: ids stay theirs)
    exhausted = False
    try:
        while True:
            while not suspects and not exhausted and len(pending) < inflight:
                chunk = _take(it, chunksize)
                if not chunk:
                    exhausted = True
                    break
                pending[pool.submit(run_chunk, fn, chunk)] = chunk
            if not pending:
                if not suspects:
                    return
                task = suspects.popleft()        # alone, so a task that kills its worker is known
                try:
                    yield pool.submit(run_chunk, fn, [task]).result()
                except Exception as e:  # noqa: BLE001 - the worker died with the task alone in it
                    if own:
                        pool.restart()
                    if alone_once.get(id(task)) is task:
                        yield [_died(died, task, e)]
                    else:
                        alone_once[id(task)] = task
                        suspects.appendleft(task)
                continue
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            broken = False
            for f in done:
                chunk = pending.pop(f)
                try:
                    recs = f.result()
                except Exception:  # noqa: BLE001 - a lost worker: retry its tasks once, alone
                    suspects.extend(chunk)
                    broken = True
                    continue
                yield recs
            if broken and own:
                for f in list(pending):          # the whole local pool is broken: all in flight are suspects
                    try:
                        recs = f.result()
                    except Exception:  # noqa: BLE001
                        suspects.extend(pending.pop(f))
                        continue
                    pending.pop(f)
                    yield recs
                pool.restart()
    finally:
        if own:
            pool.shutdown()


def _died(died, task, e: BaseException) -> dict:
    msg = one_line(f"worker died twice running this task alone ({type(e).__name__}: {e})")
    if died is None:
        return {"status": "died", "message": msg}
    return died(task, msg)


def _n_workers(executor) -> int:
    for attr in ("_max_workers", "workers"):
        n = getattr(executor, attr, None)
        if isinstance(n, int):
            return n
    client = getattr(executor, "_client", None)
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # noqa: BLE001 - a guess only sets how many chunks are in flight
            return 4
    return 4


def _take(it, n: int) -> list:
    out = []
    for x in it:
        out.append(x)
        if len(out) >= n:
            break
    return out


# ---------------------------------------------------------------------------- progress
class Progress:
    """Progress of ``n`` tasks on stderr: a tqdm bar (rate, time left) on a terminal, else
    one plain line every ``every`` seconds and one at the end."""

    def __init__(self, n: int, label: str = "cases", every: float = 10.0, stream=None, enabled: bool = True) -> None:
        self.n, self.label, self.every = n, label, every
        self.stream = stream if stream is not None else sys.stderr
        self.done = self.bad = 0
        self.t0 = self.t_last = time.perf_counter()
        self.bar = None
        self.enabled = enabled and n > 0
        if self.enabled and getattr(self.stream, "isatty", lambda: False)():
            try:
                import tqdm

                tqdm.tqdm.monitor_interval = 0       # no monitor thread (the local pool forks)
                self.bar = tqdm.tqdm(total=n, unit=label.rstrip("s") or "it", file=self.stream, dynamic_ncols=True)
            except ImportError:
                self.bar = None

    def update(self, k: int, bad: int = 0) -> None:
        self.done += k
        self.bad += bad
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(k)
            if bad:
                self.bar.set_postfix(not_ok=self.bad)
            return
        t = time.perf_counter()
        if t - self.t_last >= self.every:
            self.t_last = t
            print(self.line(), file=self.stream, flush=True)

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        rate = self.done / el if el > 0 else float("nan")
        left = (self.n - self.done) / rate if rate and rate == rate and rate > 0 else float("nan")
        pct = 100.0 * self.done / self.n if self.n else 100.0
        return (f"bxopt: {self.done}/{self.n} {self.label} ({pct:.0f} %), {rate:.1f} {self.label}/s, "
                f"{'?' if math.isnan(left) else f'{left:.0f}'} s left, {self.bad} not ok")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            print(self.line(), file=self.stream, flush=True)


# ---------------------------------------------------------------------------- run_batch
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


def _died_record(job, msg: str) -> dict:
    return {"status": "died", "message": msg, "index": job[0], "wall_s": float("nan")}


def run_batch(scenarios: Iterable[Scenario], *, workers: int = 1, executor=None, out: str | Path | None = None,
              reduce: Callable = summarize, chunksize: int = 8, force: bool = False,
              progress: Callable[[int], None] | None = None) -> BatchResult:
    """Simulate every scenario; keep records in memory or stream them to ``out`` (JSON
    lines in the scenarios' order, each flushed before it is reported). An existing
    ``out`` is refused unless ``force``."""
    from functools import partial

    refuse_spawned_rerun()
    t0 = time.perf_counter()
    path = Path(out) if out is not None else None
    if path is not None and path.exists() and not force:
        raise InputError(str(path), "exists; remove it or pass force=True to overwrite")
    fh = path.open("w") if path is not None else None
    records: list[dict] = []
    n = n_ok = 0
    held: dict[int, dict] = {}              # finished out of order, waiting for the ones before
    try:
        for recs in map_tasks(partial(run_one, reduce=reduce), enumerate(scenarios), workers=workers,
                              executor=executor, chunksize=chunksize, died=_died_record):
            held.update((r["index"], r) for r in recs)
            ready = []
            while n + len(ready) in held:
                ready.append(held.pop(n + len(ready)))
            if not ready:
                continue
            if fh is not None:
                fh.write("".join(json.dumps(r, default=float) + "\n" for r in ready))
                fh.flush()
            else:
                records.extend(ready)
            for r in ready:
                n += 1
                n_ok += r["status"] == "ok"
                if progress is not None:
                    progress(n)
    finally:
        if fh is not None:
            fh.close()
    return BatchResult(n=n, n_ok=n_ok, wall_s=time.perf_counter() - t0, records=records, path=path)
