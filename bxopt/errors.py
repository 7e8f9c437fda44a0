"""Errors a user can act on: bad input and solver failures."""

from __future__ import annotations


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
