"""Errors a user can act on: bad input and solver failures."""

from __future__ import annotations


class InputError(ValueError):
    """Invalid scenario or parameter: names the field and what is allowed.

    The CLI prints ``str(err)`` as one line and exits with status 2.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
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
