"""Several birds' run graphs evaluated side by side on the machine's cores.

One design for several birds puts each bird's ``DifferentiableRun.graph`` in the NLP; in one
process IPOPT evaluates them (and their forward sensitivities, the expensive part: IDAS
with nd + ne seeds) one after the other. ``JointGraph`` is the birds' graphs as one CasADi
Function of x = [d, tau_0, tau_1, ...] whose value and Jacobian are computed by a fork pool
of workers, each holding the runs it inherited when the pool was created (so nothing but
numbers crosses the process boundary). Bird b's outputs depend on d and tau_b only; the
Jacobian's other blocks are zero. Values and Jacobians are those of the runs themselves (the
same Functions, evaluated elsewhere): ``tests/test_optimize.py`` compares them.
"""

from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np

from ..backends.idas import quiet_streams
from ..gradients import DenseCallback

#: The runs a worker evaluates (set in the parent before the pool forks).
_RUNS: list = []


def _value(args: tuple) -> list[np.ndarray]:
    b, d, tau = args
    with quiet_streams():           # an IDAS failure's own lines and CasADi's input dump: the
        return [np.asarray(v).ravel() for v in _RUNS[b].graph(d, tau)]   # message is recorded


def _jacobian(args: tuple) -> list[np.ndarray]:
    """Bird b's outputs' Jacobians w.r.t. [d, tau_b]."""
    b, d, tau = args
    with quiet_streams():
        return _RUNS[b].graph_jacobian(d, tau)


def workers_for(n_birds: int) -> int:
    """Worker processes for n birds: one per bird, at most the cores (1: no pool)."""
    return max(1, min(n_birds, os.cpu_count() or 1))


class JointGraph(DenseCallback):
    """x = [d, tau_0, ..., tau_{B-1}] -> the birds' graph outputs (y, r, imp, t, T of bird 0,
    then bird 1, ...), all in one column; evaluated by a pool of ``workers`` processes."""

    def __init__(self, runs: list, workers: int, name: str = "joint_graph") -> None:
        DenseCallback.__init__(self)
        self.runs = runs
        self.nd = runs[0].d0.size
        self.ne = [r.tau0.size for r in runs]
        self.sizes = [[r.graph.numel_out(i) for i in range(r.graph.n_out())] for r in runs]
        self.n_out = sum(sum(s) for s in self.sizes)
        self.n_in = self.nd + sum(self.ne)
        global _RUNS
        _RUNS = runs
        self.pool = mp.get_context("fork").Pool(workers) if workers > 1 else None
        self._jac = None
        self._last: tuple | None = None
        self.failures: list[str] = []
        self.construct(name, {})

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool = None

    def split(self, x: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
        x = np.asarray(x, dtype=float).ravel()
        d, o, tasks = x[:self.nd], self.nd, []
        for b, ne in enumerate(self.ne):
            tasks.append((b, d, x[o:o + ne]))
            o += ne
        return tasks

    def _map(self, fn, tasks):
        """fn over the birds; None where a bird's integration fails (RuntimeError: IDAS),
        the failure's last line recorded in ``failures``. The caller then returns NaN,
        which IPOPT treats as an invalid point (a shorter step, or a stop) as it does a
        failing CasADi integrator in one process; raising here would make CasADi print
        the callback's Python traceback."""
        try:
            return self.pool.map(fn, tasks) if self.pool is not None else [fn(t) for t in tasks]
        except RuntimeError as e:
            lines = [ln for ln in str(e).splitlines() if ln.strip()]
            self.failures.append(lines[-1][:200] if lines else "RuntimeError")
            return None

    def value(self, x: np.ndarray) -> np.ndarray:
        parts = self._map(_value, self.split(x))
        if parts is None:
            return np.full(self.n_out, np.nan)
        return np.concatenate([v for p in parts for v in p])

    def jacobian_at(self, x: np.ndarray) -> np.ndarray:
        """The joint Jacobian (n_out x n_in) at x, computed once per x (cached)."""
        x = np.asarray(x, dtype=float).ravel()
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        blocks = self._map(_jacobian, self.split(x))
        if blocks is None:
            return np.full((self.n_out, self.n_in), np.nan)
        J = np.zeros((self.n_out, self.n_in))
        row, col = 0, self.nd
        for b, jb in enumerate(blocks):
            ne = self.ne[b]
            for Jo in jb:
                m = Jo.shape[0]
                J[row:row + m, :self.nd] = Jo[:, :self.nd]
                J[row:row + m, col:col + ne] = Jo[:, self.nd:]
                row += m
            col += ne
        self._last = (x.copy(), J)
        return J
