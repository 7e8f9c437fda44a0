"""Global designs in the unit cube for Sobol and Morris analyses (SALib's samplers), used
by ``bxopt.sweep`` (the cases of a sobol/morris sweep) and ``bxopt.sensitivity`` (their
indices)."""

from __future__ import annotations

import numpy as np

from .errors import InputError

GLOBAL_METHODS = ("sobol", "morris")


def require_salib() -> None:
    """SALib, or an input error saying how to install it."""
    try:
        import SALib  # noqa: F401
    except ImportError:
        raise InputError("method", "global sensitivity needs SALib: pip install 'bxopt[sensitivity]'") from None


def sample(method: str, params, n: int, seed: int) -> np.ndarray:
    """The global design in the unit cube, shape (cases, d): Sobol's (Saltelli's scheme,
    n base samples, n (d + 2) cases, first-order and total indices) or Morris's (n
    trajectories, n (d + 1) cases, 4 levels)."""
    require_salib()
    unit = {"num_vars": len(params), "names": [p.name for p in params], "bounds": [[0.0, 1.0]] * len(params)}
    if method == "sobol":
        from SALib.sample import sobol

        if n & (n - 1):
            raise InputError("n", f"Sobol sampling needs a power of 2 base samples, got {n}")
        return sobol.sample(unit, n, calc_second_order=False, seed=seed)
    if method == "morris":
        from SALib.sample import morris

        return morris.sample(unit, n, num_levels=4, seed=seed)
    raise InputError("method", f"must be one of {list(GLOBAL_METHODS)}, got {method!r}")
