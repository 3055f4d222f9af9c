"""Numerical checks shared by the test modules."""

import numpy as np


def assert_jets_match_differences(path, t, order: int, h: float) -> None:
    """Every derivative of ``path.flag(t, order)`` matches a central difference of the one below.

    The tolerance is ``1e-6`` of the derivative's own size (at least of 1).
    """
    f = path.flag(t, order)
    for k in range(1, order + 1):
        fd = (path.flag(t + h, order)[..., k - 1] - path.flag(t - h, order)[..., k - 1]) / (2 * h)
        np.testing.assert_allclose(f[..., k], fd, atol=1e-6 * max(1.0, np.abs(f[..., k]).max()))
