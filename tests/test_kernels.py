"""The compiled kernels' own helpers (:mod:`bcirl._kernels`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from bcirl._kernels import _exp_inplace


@njit
def exp_whole(x):
    """:func:`bcirl._kernels._exp_inplace` over a whole array."""
    _exp_inplace(x, 0, x.size)
    return x


def test_vectorised_exp_matches_numpy():
    x = -np.abs(np.random.default_rng(0).normal(0.0, 30.0, 5000))
    x[:4] = [0.0, -1e-300, -700.0, -708.0]
    got = exp_whole(x.copy())
    np.testing.assert_allclose(got, np.exp(x), rtol=5e-14, atol=0.0)
    far = exp_whole(np.array([-709.0, -1e4, -np.inf]))
    assert np.all(far > 0) and np.all(far <= np.exp(-708.0) * (1 + 1e-14))
