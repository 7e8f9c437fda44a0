"""Log decrement and damping ratio (Appendix A, eq. A-1)."""

import math

import numpy as np
import pytest

from bxopt.damping import damping_ratio, from_peaks, from_signal, log_decrement
from bxopt.errors import InputError


def test_thesis_case_gives_0130_not_the_printed_017():
    # Appendix A: x1 = 800, x3 = 154, n = 3 (erratum 7: the thesis prints zeta = 0.17).
    delta = log_decrement(800, 154, 3)
    zeta = damping_ratio(delta)
    assert round(delta, 3) == 0.824
    assert round(zeta, 3) == 0.130
    assert abs(zeta - 0.17) > 0.03


def test_damping_ratio_inverts_the_decrement_of_a_viscous_oscillator():
    for z in (0.0, 0.01, 0.13, 0.5, 0.9):
        delta = 2 * math.pi * z / math.sqrt(1 - z * z)
        assert damping_ratio(delta) == pytest.approx(z, abs=1e-14)


def test_from_peaks_is_the_least_squares_decrement():
    r = math.exp(-0.824)
    peaks = [800 * r**i for i in range(5)]
    delta, zeta = from_peaks(peaks)
    assert delta == pytest.approx(0.824, rel=1e-12)
    # Two peaks: with n = 2; the thesis's x1, x3 are peaks 0 and 2 of a geometric run.
    assert from_peaks([800, 154])[0] == pytest.approx(2 * log_decrement(800, 154, 3), rel=1e-12)
    assert from_peaks([800, math.sqrt(800 * 154), 154])[1] == pytest.approx(0.130, abs=5e-4)


@pytest.mark.parametrize("zeta", [0.02, 0.13, 0.3])
@pytest.mark.parametrize("offset", [0.0, 3.0])
def test_from_signal_recovers_a_synthetic_decay(zeta, offset):
    wn = 2 * math.pi / 0.06 / math.sqrt(1 - 0.13**2)   # the finger's: Td = 0.06 s at zeta 0.13
    wd = wn * math.sqrt(1 - zeta * zeta)
    t = np.arange(0.0, 1.0, 5e-4)
    x = offset + 800 * np.exp(-zeta * wn * t) * np.cos(wd * t + 0.4)
    fit = from_signal(t, x)                            # baseline = mean of the record
    assert fit.zeta == pytest.approx(zeta, abs=1e-3)
    assert fit.omega_n == pytest.approx(wn, rel=1e-3)
    assert fit.period == pytest.approx(2 * math.pi / wd, rel=1e-4)
    assert fit.amplitudes.size >= 2
    # With the true rest level, reading plain peaks (as A-1 does) is exact as well.
    assert from_signal(t, x, baseline=offset, method="peak").zeta == pytest.approx(zeta, abs=1e-3)


@pytest.mark.parametrize("args, field", [
    ((0, 154, 3), "x1"), ((-800, 154, 3), "x1"), ((math.nan, 154, 3), "x1"),
    ((800, 0, 3), "xn"), ((800, 800, 3), "xn"), ((154, 800, 3), "xn"),
    ((800, 154, 1), "n"), ((800, 154, 2.5), "n"), ((800, 154, True), "n"), ((800, 154, "3"), "n"),
])
def test_log_decrement_rejects_bad_input(args, field):
    with pytest.raises(InputError) as e:
        log_decrement(*args)
    assert e.value.field == field


def test_other_bad_inputs_raise_naming_the_argument():
    cases = [
        (lambda: damping_ratio(-0.1), "delta"),
        (lambda: damping_ratio(math.inf), "delta"),
        (lambda: from_peaks([1.0]), "peaks"),
        (lambda: from_peaks(3.0), "peaks"),
        (lambda: from_peaks([1.0, 2.0]), "peaks"),        # growing
        (lambda: from_peaks([1.0, -0.5]), "peaks[1]"),
        (lambda: from_signal([0, 1, 2, 3, 4], [1, 2, 3]), "x"),
        (lambda: from_signal([0, 1, 1, 3, 4], [0, 1, 0, 1, 0]), "t"),
        (lambda: from_signal(np.arange(6.0), np.arange(6.0)), "x"),   # no peak
        (lambda: from_signal(np.arange(6.0), np.zeros(6), method="fft"), "method"),
    ]
    for f, field in cases:
        with pytest.raises(InputError) as e:
            f()
        assert e.value.field == field, (field, str(e.value))
    assert "must be" in str(e.value)
