"""Errors a user can act on: bad input and solver failures."""

from __future__ import annotations

from enum import StrEnum


class InputError(ValueError):
    """Invalid scenario or parameter: names the field and what is allowed.

    The CLI prints ``str(err)`` as one line and exits with status 2.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        #: (value, lo, hi, lo_open, hi_open) when raised by a range check (``check_range``):
        #: lets a reader re-state the range in the user's units (degrees for ``_deg`` keys)
        self.bounds: tuple | None = None
        super().__init__(f"{field}: {message}")

    def __reduce__(self):
        """Picklable (a worker process's error reaches the parent whole), subclasses too."""
        return _rebuild_input_error, (type(self), self.field, self.message, self.bounds)


def _rebuild_input_error(cls, field: str, message: str, bounds):
    e = InputError.__new__(cls)
    InputError.__init__(e, field, message)
    e.bounds = bounds
    return e


class SolverError(RuntimeError):
    """IDAS (or the initialization) failed in a phase.

    ``partial`` holds the trajectory computed up to the failure (or None), so a long
    run loses nothing it computed.
    """

    def __init__(self, phase: str, t: float, reason: str, hint: str, partial=None) -> None:
        self.phase = phase
        self.t = t
        self.reason = reason
        self.hint = hint
        self.partial = partial
        super().__init__(f"phase {phase} failed near t = {t:.6g} s: {reason}. Try: {hint}")


def solver_reason(msg: str, known: tuple[tuple[str, str], ...], unknown: str) -> tuple[str, bool]:
    """One line from a SUNDIALS error message: the text of the first ``known`` (flag, text)
    whose flag occurs in it, else its last line (or ``unknown``); and whether it was known."""
    for key, text in known:
        if key in msg:
            return text, True
    return (msg.strip().splitlines()[-1][:200] if msg.strip() else unknown), False


class TransitionError(RuntimeError):
    """A transition map failed (the flattening's Newton did not converge, or an impact's KKT
    matrix is singular); the simulation reports it as a solver failure of its phase."""


class Status(StrEnum):
    """How a run ended (both backends, ``Trajectory.status``; the values are the strings
    the results and batch records have always used)."""

    OK = "ok"
    EVENT_LIMIT = "event_limit"
    SOLVER_FAILURE = "failed"
    INPUT_ERROR = "invalid"
    INTERRUPTED = "incomplete"        # stopped (Ctrl-C, SIGTERM, a wall-clock limit): what it computed is kept

    @property
    def text(self) -> str:
        """One line for a person."""
        return _STATUS_TEXT[self]


_STATUS_TEXT = {
    Status.OK: "ok",
    Status.EVENT_LIMIT: "a phase reached the limit of events one run may record (raise contact.max_contacts or "
                        "check for chattering contact)",
    Status.SOLVER_FAILURE: "the integrator or a transition map failed",
    Status.INPUT_ERROR: "the scenario is invalid",
    Status.INTERRUPTED: "the run was stopped before its end (Ctrl-C, SIGTERM or solver.max_wall_s)",
}

#: Failure reasons, one table: SUNDIALS return flags (IDAS: the DAE; CVODES: the joint-angle
#: ODE) and the compiled engine's return codes (csrc/dopri5.c, csrc/hybrid.c).
SUNDIALS_REASONS: dict[str, str] = {
    "IDA_TOO_MUCH_WORK": "too many steps (IDA_TOO_MUCH_WORK)",
    "IDA_CONV_FAIL": "Newton iterations did not converge (IDA_CONV_FAIL)",
    "IDA_ERR_FAIL": "error test failed repeatedly (IDA_ERR_FAIL)",
    "IDA_LSETUP_FAIL": "linear solver set-up failed, the KKT matrix may be singular",
    "CV_TOO_MUCH_WORK": "too many steps (CV_TOO_MUCH_WORK)",
    "CV_CONV_FAILURE": "corrector iterations did not converge (CV_CONV_FAILURE)",
    "CV_ERR_FAILURE": "error test failed repeatedly (CV_ERR_FAILURE)",
    "CV_TOO_CLOSE": "output interval too short (CV_TOO_CLOSE)",
}
COMPILED_REASONS: dict[int, str] = {
    0: "ok", 1: "event", -1: "too many steps",
    -2: "step size below 1e-14 (the equations may be stiff or singular here)",
    -3: "the right-hand side is not finite",
    -10: "too many events in one phase", -11: "the flattening projection did not converge",
    -12: "the impact's KKT matrix is singular",
}
#: The compiled phase loop's code for its event limit (Status.EVENT_LIMIT).
COMPILED_EVENT_LIMIT = -10


def sundials_reason(msg: str, solver: str, unknown: str | None = None) -> tuple[str, bool]:
    """One line from a SUNDIALS error message of ``solver`` ("IDAS" or "CVODES"): the text of
    its flag (``SUNDIALS_REASONS``), else the message's last line; and whether it was known."""
    prefix = {"IDAS": "IDA_", "CVODES": "CV_"}[solver]
    known = tuple((k, v) for k, v in SUNDIALS_REASONS.items() if k.startswith(prefix))
    return solver_reason(msg, known, unknown or f"unknown {solver} failure")


def compiled_reason(rc: int) -> str:
    """The compiled engine's return code as text."""
    return COMPILED_REASONS.get(rc, f"code {rc}")


class RunInterrupted(KeyboardInterrupt):
    """The run was stopped by Ctrl-C or SIGTERM before its end; ``partial`` holds what was
    computed (status "incomplete"). A KeyboardInterrupt, so a batch or a caller's loop stops
    as on any Ctrl-C; the CLI writes the partial trajectory and exits with status 130.
    (A run past ``solver.max_wall_s`` is a SolverError with such a partial, exit 3.)"""

    def __init__(self, phase: str, t: float, reason: str, partial=None) -> None:
        self.phase, self.t, self.reason, self.partial = phase, t, reason, partial
        super().__init__(f"phase {phase} stopped at t = {t:.6g} s: {reason}; the partial trajectory up to the "
                         "stop is kept")

    def __str__(self) -> str:
        return self.args[0]
