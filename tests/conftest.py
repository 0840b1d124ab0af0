"""Shared test set-up: float64 JAX (importing shelljax enables it) and seeded RNGs.

Oracles and finite-difference helpers live in :mod:`oracles` (NumPy only); pytest's
default import mode puts this directory on ``sys.path``, so tests ``import oracles``.

JAX's compilation cache goes to a temporary directory (removed at exit), never the
user's cache, for the subprocesses tests start (CLI runs, sweep workers share it); set
``SHELLJAX_TEST_CACHE_DIR`` to keep one across runs instead. This process itself does
not use it: after a few thousand compilations in one process, XLA's executable
(de)serialisation aborted the interpreter twice on 2026-12-18 (``Fatal Python error:
Aborted`` in ``put_executable_and_time`` / ``get_executable_and_time``, not reproducible
in a test run alone), and a suite must not die of it.
"""

import atexit
import os
import shutil
import tempfile

if os.environ.get("SHELLJAX_TEST_CACHE_DIR"):
    os.environ["SHELLJAX_CACHE_DIR"] = os.environ["SHELLJAX_TEST_CACHE_DIR"]
else:
    os.environ["SHELLJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="shelljax-test-cache-")
    atexit.register(shutil.rmtree, os.environ["SHELLJAX_CACHE_DIR"], ignore_errors=True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import shelljax  # noqa: E402, F401  (enables jax_enable_x64 before any test builds arrays)
from shelljax import _config  # noqa: E402

_config.configure()  # the set-up runs now (not at the first jax import), then:
import jax  # noqa: E402

jax.config.update("jax_enable_compilation_cache", False)

FD_STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


@pytest.fixture
def rng():
    return np.random.default_rng(20181)
