"""Input checks: a value, a vector, a sampled series, each failing with a one-line
InputError that names the field and the allowed range (every module's checks use these)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from .errors import InputError

__all__ = ["check_int", "check_range", "check_series", "check_vec", "finite", "short_repr"]


def finite(name: str, x: float) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError, OverflowError):
        raise InputError(name, f"must be a number, got {short_repr(x)}") from None
    if not math.isfinite(x):
        raise InputError(name, f"must be finite, got {x!r}")
    return x


def short_repr(x, n: int = 60) -> str:
    """repr(x) cut to n characters (an error message stays one short line)."""
    r = repr(x)
    return r if len(r) <= n else r[:n - 3] + "..."


def check_range(name: str, x: float, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``float(x)`` or raise InputError naming ``name`` and the allowed range."""
    if type(x) is not float or x - x != 0.0:        # not a finite float (inf - inf, nan - nan: nan)
        x = finite(name, x)
    if not _inside(x, lo, hi, lo_open, hi_open):
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        err = InputError(name, f"must be in {left}{lo_s}, {hi_s}{right}, got {x:g}")
        err.bounds = (x, lo, hi, lo_open, hi_open)
        raise err
    return x


def _inside(x: float, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> bool:
    """Whether the finite x lies in the range (``None``: no bound on that side)."""
    return (lo is None or (x > lo if lo_open else x >= lo)) and (hi is None or (x < hi if hi_open else x <= hi))


def check_int(name: str, x: float, lo: int, hi: int) -> int:
    """Return ``x`` as an int in [lo, hi], or raise InputError (a fraction is refused, not cut)."""
    v = check_range(name, x, lo, hi)
    if v != int(v):
        raise InputError(name, f"must be a whole number in [{lo}, {hi}], got {v:g}")
    return int(v)


def check_vec(name: str, xs: Sequence[float], n: int, lo: float | None = None,
              hi: float | None = None, lo_open: bool = False) -> tuple[float, ...]:
    """Validate a length-``n`` vector elementwise."""
    if isinstance(xs, (str, bytes, dict, set)) or not hasattr(xs, "__len__"):
        raise InputError(name, f"must be a list of {n} numbers, got {short_repr(xs)}")
    if len(xs) != n:
        raise InputError(name, f"must have {n} entries, got {len(xs)}")
    if all(type(x) is float and x - x == 0.0 and _inside(x, lo, hi, lo_open, False) for x in xs):
        return tuple(xs)                            # finite floats in range: what check_range returns
    return tuple(check_range(f"{name}[{i}]", x, lo, hi, lo_open=lo_open) for i, x in enumerate(xs))


def check_series(t, y, y_name: str, min_n: int = 2):
    """Validate a sampled signal: t 1-D, finite, strictly increasing, >= min_n samples;
    y finite with t's shape. Returns both as float arrays."""
    import numpy as np

    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float)
    if tt.ndim != 1 or tt.size < min_n:
        raise InputError("t", f"must be a 1-D array of >= {min_n} sample times, got shape {tt.shape}")
    if yy.shape != tt.shape:
        raise InputError(y_name, f"must have the shape of t {tt.shape}, got {yy.shape}")
    if not np.all(np.isfinite(tt)):
        raise InputError("t", "must be finite")
    if not np.all(np.isfinite(yy)):
        raise InputError(y_name, "must be finite")
    if not np.all(np.diff(tt) > 0):
        raise InputError("t", "must be strictly increasing")
    return tt, yy
