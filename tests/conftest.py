"""Shared test set-up: float64 JAX (importing shelljax enables it) and seeded RNGs.

Oracles and finite-difference helpers live in :mod:`oracles` (NumPy only); pytest's
default import mode puts this directory on ``sys.path``, so tests ``import oracles``.
"""

import numpy as np
import pytest

import shelljax  # noqa: F401  (enables jax_enable_x64 before any test builds arrays)

FD_STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


@pytest.fixture
def rng():
    return np.random.default_rng(20181)
