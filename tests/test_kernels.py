"""The compiled kernels' own helpers (:mod:`bcirl._kernels`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from bcirl._kernels import _exp_inplace, _heapsort, _log_into


@njit
def exp_whole(x):
    """:func:`bcirl._kernels._exp_inplace` over a whole array."""
    _exp_inplace(x, 0, x.size)
    return x


@njit
def exp_part(x, lo, hi):
    """:func:`bcirl._kernels._exp_inplace` over ``x[lo:hi]``."""
    _exp_inplace(x, lo, hi)
    return x


@njit
def log_whole(x):
    """:func:`bcirl._kernels._log_into` over a whole array."""
    out = np.empty_like(x)
    _log_into(x, out, x.size)
    return out


def test_vectorised_exp_matches_numpy():
    x = -np.abs(np.random.default_rng(0).normal(0.0, 30.0, 5000))
    x[:6] = [0.0, -1e-300, -700.0, -708.0, -0.5 * np.log(2.0), -1.5 * np.log(2.0)]
    got = exp_whole(x.copy())
    np.testing.assert_allclose(got, np.exp(x), rtol=5e-14, atol=0.0)
    far = exp_whole(np.array([-709.0, -1e4, -np.inf]))
    assert np.all(far > 0) and np.all(far <= np.exp(-708.0) * (1 + 1e-14))


def test_vectorised_log_is_within_two_ulp_of_numpy():
    rng = np.random.default_rng(1)
    # the kernels' sums of exp(Q - max Q) lie in [1, n_actions]; the helper
    # holds for any positive normal number
    x = np.concatenate(
        [
            1.0 + rng.uniform(0.0, 11.0, 20000),
            1.0 + rng.uniform(0.0, 1e-9, 2000),
            np.exp(rng.uniform(-700.0, 700.0, 2000)),
            [1.0, np.sqrt(2.0), np.nextafter(np.sqrt(2.0), 0.0), 2.0, 0.5, 1e-300],
        ]
    )
    got = log_whole(x)
    want = np.log(x)
    assert got[np.flatnonzero(x == 1.0)[0]] == 0.0
    ulps = np.abs(got - want) / np.spacing(np.abs(want) + (want == 0))
    assert np.max(ulps) <= 2.0


def test_a_value_does_not_depend_on_its_position():
    # The compiler's vector body and its scalar remainder must compute each
    # element alike: the kernels' results may not depend on where a value
    # sits in the level (so a pair's figures are the same alone or in a group)
    rng = np.random.default_rng(2)
    x = -rng.exponential(5.0, 203)
    whole_exp = exp_whole(x.copy())
    whole_log = log_whole(1.0 - x)
    for lo in range(9):
        part = exp_part(x.copy(), lo, x.size)
        np.testing.assert_array_equal(part[lo:], whole_exp[lo:])
        np.testing.assert_array_equal(log_whole(1.0 - x[lo:]), whole_log[lo:])
    for i in range(x.size):
        np.testing.assert_array_equal(exp_whole(x[i : i + 1].copy()), whole_exp[i])
        np.testing.assert_array_equal(log_whole(1.0 - x[i : i + 1]), whole_log[i])


def test_heapsort_sorts_like_numpy():
    rng = np.random.default_rng(3)
    for n in [*range(12), 100, 1001]:
        for _ in range(10):
            a = rng.integers(-5, 5 + n, size=n).astype(np.int64)  # with repeats
            b = a.copy()
            _heapsort(b)
            assert np.array_equal(b, np.sort(a))
