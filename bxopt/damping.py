"""Damping ratio from a free-vibration decay: the logarithmic decrement of Appendix A.

The thesis measures the free vibration of a rubber finger (Appendix A, Fig. A-2) and uses
(A-1) [Ogata, 2004]::

    delta = ln(x1 / xn) / (n - 1),      zeta = delta / sqrt(4 pi^2 + delta^2)

with x1 and xn the 1st and n-th successive peaks (same sign, one damped period apart).
Its data x1 = 800, x3 = 154, n = 3 give delta = 0.824 and zeta = 0.130; the thesis prints
0.17 (erratum 7 in the thesis notes). Amplitudes are in any consistent unit (the thesis's
are sensor counts); only their ratios matter.

For a viscously damped single-DOF oscillator x = A exp(-zeta wn t) cos(wd t + phi),
successive maxima are exactly one damped period Td = 2 pi / wd apart and their ratio is
exp(delta) with delta = 2 pi zeta / sqrt(1 - zeta^2), which is what the inversion above
undoes; wn = wd / sqrt(1 - zeta^2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .checks import check_series
from .errors import InputError

#: Appendix A's data (A-1): first and third peak of Fig. A-2 (sensor units) and n.
THESIS_X1 = 800.0
THESIS_XN = 154.0
THESIS_N = 3
#: Period of the finger response printed under (A-1), s.
THESIS_PERIOD = 0.06


def _amplitude(name: str, x: float) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise InputError(name, f"must be a positive number, got {x!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise InputError(name, f"must be a finite amplitude > 0, got {x!r}")
    return x


def log_decrement(x1: float, xn: float, n: int) -> float:
    """Logarithmic decrement delta = ln(x1/xn)/(n-1) (A-1), dimensionless.

    x1, xn: the 1st and n-th successive peak amplitudes, > 0 with x1 > xn (a decay).
    n: index of the second peak counted from x1 = 1, an integer >= 2.
    """
    x1 = _amplitude("x1", x1)
    xn = _amplitude("xn", xn)
    if isinstance(n, float) and n.is_integer():
        n = int(n)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise InputError("n", f"must be an integer >= 2 (peak index of xn), got {n!r}")
    n = int(n)
    if n < 2:
        raise InputError("n", f"must be an integer >= 2 (peak index of xn), got {n}")
    if not xn < x1:
        raise InputError("xn", f"must be < x1 = {x1:g} (a decaying response), got {xn:g}")
    return math.log(x1 / xn) / (n - 1)


def damping_ratio(delta: float) -> float:
    """Damping ratio zeta = delta / sqrt(4 pi^2 + delta^2) from the log decrement (A-1).

    delta: logarithmic decrement per period, finite and >= 0. Returns zeta in [0, 1).
    """
    try:
        d = float(delta)
    except (TypeError, ValueError):
        raise InputError("delta", f"must be a number >= 0, got {delta!r}") from None
    if not (math.isfinite(d) and d >= 0.0):
        raise InputError("delta", f"must be finite and >= 0, got {delta!r}")
    return d / math.sqrt(4.0 * math.pi**2 + d * d)


def from_peaks(peaks: Sequence[float]) -> tuple[float, float]:
    """(delta, zeta) from successive peak amplitudes p_0, p_1, ... (one period apart).

    delta is minus the least-squares slope of ln(p_i) against i, so with two peaks it is
    (A-1) with n = 2 and with more it averages the decay. Needs >= 2 peaks, all finite and
    > 0, decaying on the whole (fitted delta > 0).
    """
    if isinstance(peaks, (str, bytes)) or not hasattr(peaks, "__len__"):
        raise InputError("peaks", f"must be a sequence of >= 2 positive amplitudes, got {peaks!r}")
    p = [_amplitude(f"peaks[{i}]", x) for i, x in enumerate(peaks)]
    if len(p) < 2:
        raise InputError("peaks", f"must hold >= 2 successive peak amplitudes, got {len(p)}")
    i = np.arange(len(p), dtype=float)
    y = np.log(np.asarray(p))
    ic = i - i.mean()
    slope = float(np.dot(ic, y - y.mean()) / np.dot(ic, ic))
    delta = -slope
    if not delta > 0.0:
        raise InputError("peaks", f"must decay (fitted log decrement {delta:.4g} is not > 0)")
    return delta, damping_ratio(delta)


@dataclass(frozen=True)
class DecayFit:
    """Result of :func:`from_signal`.

    delta: log decrement per period (-); zeta: damping ratio (-); period: damped period
    Td (s); omega_d = 2 pi / Td and omega_n = omega_d / sqrt(1 - zeta^2) (rad/s);
    t_peaks: times of the positive peaks used (s); amplitudes: the amplitude fitted for
    each (signal units, see ``method``); baseline: the level subtracted to find the peaks.
    """

    delta: float
    zeta: float
    period: float
    omega_d: float
    omega_n: float
    t_peaks: np.ndarray
    amplitudes: np.ndarray
    baseline: float


def _refine(tt: np.ndarray, y: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertex of the parabola through samples k-1, k, k+1: (time, value)."""
    t1, y1 = tt[k], y[k]
    h0, h2 = tt[k - 1] - t1, tt[k + 1] - t1
    d0, d2 = (y[k - 1] - y1) / h0, (y[k + 1] - y1) / h2
    q = (d0 - d2) / (h0 - h2)          # y = y1 + p s + q s^2, s = t - t1
    p = d0 - q * h0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(q != 0, -p / (2 * q), 0.0)
    s = np.clip(s, h0, h2)
    return t1 + s, y1 + p * s + q * s * s


def from_signal(t: Sequence[float], x: Sequence[float], baseline: float | None = None,
                method: str = "peak-to-trough", min_fraction: float = 0.02) -> DecayFit:
    """Fit delta, zeta, the damped period and wn to a logged free decay x(t).

    t: sample times, s, strictly increasing (>= 5 samples); x: the signal, same length
    (any unit). baseline: the rest level; None takes the mean of x. The positive peaks
    are the local maxima above the baseline, each refined by a parabola through its three
    samples; the run from the largest peak on is used, up to the first one whose
    amplitude falls below ``min_fraction`` of the first (noise floor). The record should
    be clean (smooth a noisy one first): every local maximum counts.

    method: how each peak's amplitude is measured.
      "peak-to-trough" (default): half of (peak - the deepest trough before the next
      peak). For a viscous decay these are exactly geometric whatever the offset, so the
      result does not depend on the baseline (the mean of a finite record misses the rest
      level by about A zeta / (wn T_record)); the last peak is dropped (no trough after it).
      "peak": peak - baseline, as (A-1) reads amplitudes; exact only with the true rest level.

    delta is :func:`from_peaks` of the amplitudes; the period is the least-squares slope of
    the peak times against their index.
    """
    tt, xx = check_series(t, x, "x", min_n=5)
    if method not in ("peak-to-trough", "peak"):
        raise InputError("method", f"must be 'peak-to-trough' or 'peak', got {method!r}")
    if not (math.isfinite(min_fraction) and 0.0 <= min_fraction < 1.0):
        raise InputError("min_fraction", f"must be in [0, 1), got {min_fraction!r}")
    c = float(np.mean(xx)) if baseline is None else float(baseline)
    if not math.isfinite(c):
        raise InputError("baseline", f"must be finite, got {baseline!r}")
    y = xx - c
    mid = y[1:-1]
    k = np.nonzero((mid > 0) & (mid >= y[:-2]) & (mid > y[2:]))[0] + 1
    if k.size == 0:
        raise InputError("x", "has no positive peak above the baseline")
    tp, yp = _refine(tt, y, k)
    start = int(np.argmax(yp))
    k, tp, yp = k[start:], tp[start:], yp[start:]
    if method == "peak":
        amp = yp
    else:
        # Deepest sample between successive peaks (a true interior minimum), refined.
        kt = np.array([k[j] + int(np.argmin(y[k[j]:k[j + 1]])) for j in range(k.size - 1)], dtype=int)
        _, yt = _refine(tt, y, kt) if kt.size else (kt, np.zeros(0))
        tp, amp = tp[: kt.size], 0.5 * (yp[: kt.size] - yt)
    low = np.nonzero(amp < min_fraction * amp[0])[0] if amp.size else np.zeros(0, dtype=int)
    if low.size:
        tp, amp = tp[: low[0]], amp[: low[0]]
    if amp.size < 2:
        raise InputError("x", f"needs >= 2 successive peaks above the noise floor ({min_fraction:g} of the "
                              f"first) with method {method!r}, found {amp.size}")
    delta, zeta = from_peaks(amp)
    i = np.arange(tp.size, dtype=float)
    ic = i - i.mean()
    period = float(np.dot(ic, tp - tp.mean()) / np.dot(ic, ic))
    omega_d = 2.0 * math.pi / period
    omega_n = omega_d / math.sqrt(1.0 - zeta * zeta)
    return DecayFit(delta, zeta, period, omega_d, omega_n, tp, amp, c)
