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


class RunInterrupted(SolverError):
    """The run was stopped (Ctrl-C, or a limit such as ``solver.max_wall_s``) before its end;
    ``partial`` holds what was computed. The CLI writes it marked "incomplete" and exits
    with status 130 (interrupt) or 3 (a limit)."""

    def __init__(self, phase: str, t: float, reason: str, hint: str, partial=None, signal: bool = True) -> None:
        super().__init__(phase, t, reason, hint, partial)
        self.signal = signal
        self.args = (f"phase {phase} stopped at t = {t:.6g} s: {reason}. {hint}",)

    def __str__(self) -> str:
        return self.args[0]
