"""What every backend shares: the Backend protocol, a phase's segments, a phase's
failure, and the run's control (progress, wall-clock limit, stop requests)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..errors import Status

if TYPE_CHECKING:
    from ..params import Phase, Scenario

__all__ = ["CONTROL", "PROGRESS_EVERY_S", "STOP_REQUESTS", "Backend", "PhaseFailure", "RunControl", "Segment",
           "Stopped", "request_stop"]

#: Least time between two progress lines of a long phase, s.
PROGRESS_EVERY_S = 5.0


@dataclass
class Segment:
    """One mode's stretch of a phase: mode, phase-local times (s), channels, end state."""

    mode: str
    t: np.ndarray                 # phase-local times
    ch: Mapping                   # channel name -> samples
    x_end: np.ndarray
    stats: dict = field(default_factory=dict)
    loss_before: float = 0.0      # energy removed by the event that starts this segment, J
    mat: np.ndarray | None = None  # the channels as rows (ch's order), when computed that way
    block: tuple | None = None     # (M, a, b): mat is M[:-2, a:b] of its phase's matrix (2 rows spare)


class Backend(Protocol):
    """A way to integrate a phase (``bxopt.backends.BACKENDS``: "dae", "joint-ode",
    "compiled"); every one applies the hybrid rules of ``bxopt.hybrid.rules``."""

    name: str

    def supports(self, phase: Phase) -> bool:
        """Whether this backend runs the phase (else the DAE backend does)."""

    def prepare(self, scenario: Scenario, phases: list[Phase]) -> None:
        """Build what the scenario's ``phases`` that this backend runs need before the
        first phase (may be nothing)."""

    def model_and_params(self, scenario: Scenario, phase: Phase, mode: str, theta0: float, T: float, yaw: float,
                         slope: float, plan) -> tuple:
        """The phase's model in a mode (with mech, init, impact ...) and its p."""

    def run_phase(self, scenario: Scenario, phase: Phase, theta0: float, T_end: float, x0: np.ndarray, mode: str,
                  events: list, t_global0: float, yaw: float = 0.0, slope: float | None = None,
                  plan: tuple[float, float] | None = None) -> tuple[list[Segment], str]:
        """Integrate one phase from x0 in ``mode``, switching modes at events (appended to
        ``events``); returns its segments and end mode, or raises PhaseFailure."""


@dataclass
class RunControl:
    """A run's progress callback, start and wall-clock limit (``simulate`` sets it)."""

    progress: Callable[[str], None] | None
    max_wall_s: float
    t0: float = field(default_factory=time.perf_counter)
    last: float = field(default_factory=time.perf_counter)

    def check(self) -> None:
        if STOP_REQUESTS:
            raise Stopped(STOP_REQUESTS[-1], signal=True)
        if time.perf_counter() - self.t0 > self.max_wall_s:
            raise Stopped(f"the run exceeded solver.max_wall_s = {self.max_wall_s:g} s", signal=False)

    def report(self, msg: str) -> None:
        now = time.perf_counter()
        if self.progress and now - self.last >= PROGRESS_EVERY_S:
            self.last = now
            self.progress(f"{msg} ({now - self.t0:.0f} s)")


CONTROL: ContextVar[RunControl | None] = ContextVar("bxopt_run_control", default=None)
#: Reasons a stop was requested (``request_stop``; a signal handler may append): the run
#: stops at its next check (between phases, chunks of a long phase, blocks of channels).
STOP_REQUESTS: list[str] = []


def request_stop(reason: str) -> None:
    """Ask the running ``simulate`` to stop at its next check, keeping what it computed
    (safe from a signal handler: it only appends to a list)."""
    STOP_REQUESTS.append(reason)


class Stopped(Exception):
    """A run stopped before its end (Ctrl-C or a limit); ``res`` what a phase computed."""

    def __init__(self, reason: str, signal: bool, res: dict | None = None, s_end: float = 0.0) -> None:
        super().__init__(reason)
        self.reason, self.signal, self.res, self.s_end = reason, signal, res, s_end
        self.ch: dict | None = None


class PhaseFailure(Exception):
    """A phase that did not finish: its segments so far, the failure's time bracket
    (global, s), the reason, the mode, a Status, and the Stopped that ended it (if any)."""

    def __init__(self, segs, ta, tb, reason, mode, status: Status = Status.SOLVER_FAILURE,
                 stopped: Stopped | None = None):
        super().__init__(reason)
        self.segs, self.ta, self.tb, self.reason, self.mode, self.status = segs, ta, tb, reason, mode, status
        self.stopped = stopped
