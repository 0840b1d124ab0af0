"""Shared test set-up: float64 JAX (importing shelljax enables it) and seeded RNGs.

Oracles and finite-difference helpers live in :mod:`oracles` (NumPy only); pytest's
default import mode puts this directory on ``sys.path``, so tests ``import oracles``.

JAX's compilation cache goes to a temporary directory (removed at exit), never the
user's cache, for this process, its pytest-xdist workers and the subprocesses tests
start; set ``SHELLJAX_TEST_CACHE_DIR`` to keep one across runs instead (``.ci/run`` does,
so that its second pass loads what the first compiled: the suite is mostly compiling,
119 s cold against 31 s warm on two modules measured).

After each test module JAX's in-memory compilation caches are cleared: every compiled
XLA CPU executable holds ~6 memory maps, and the whole suite in one process compiles
enough kernels to pass Linux's ``vm.max_map_count`` (65530), where XLA crashed
(segmentation fault or abort in compile or cache (de)serialisation at ~75 % of the
suite, 2026-12-18). Kernels a later module needs again come back from the persistent
cache.
"""

import atexit
import gc
import os
import shutil
import tempfile

if os.environ.get("SHELLJAX_TEST_CACHE_DIR"):
    os.environ["SHELLJAX_CACHE_DIR"] = os.environ["SHELLJAX_TEST_CACHE_DIR"]
elif not (os.environ.get("PYTEST_XDIST_WORKER") and os.environ.get("_SHELLJAX_TEST_CACHE")):
    # (an xdist worker inherits the main process's directory and marker: it shares it)
    os.environ["SHELLJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="shelljax-test-cache-")
    os.environ["_SHELLJAX_TEST_CACHE"] = "1"
    atexit.register(shutil.rmtree, os.environ["SHELLJAX_CACHE_DIR"], ignore_errors=True)

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import shelljax  # noqa: E402, F401  (enables jax_enable_x64 before any test builds arrays)

FD_STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_kernels():
    """Free the module's compiled executables (and their memory maps) when it ends."""
    yield
    jax.clear_caches()
    gc.collect()


@pytest.fixture
def rng():
    return np.random.default_rng(20181)


def counted_crossings(scene, x) -> int:
    """How many triangle pairs cross at x (n, 3): with self-contact every crossing, the
    glued seams' included (since 2026-12-25 every seam is put in order, as
    ``Result.intersection_free`` counts them); without it, those other than the layers a
    pin glues (the thesis' pins pull them onto each other, to cross at any depth)."""
    from shelljax.settle import COINCIDENT_DEGREES, self_intersections

    if scene.self_contact is not None:
        return len(self_intersections(scene, x))
    return len(self_intersections(scene, x, glued="seams", min_angle=COINCIDENT_DEGREES))


def settled_apart(scene, out) -> bool:
    """A :func:`shelljax.settle.settle` result converged, stable and crossing nowhere
    (:func:`counted_crossings`: for a contact-free scene, nowhere outside the glued
    seams; its ``ok`` counts those too)."""
    return out.converged and out.stability.stable and counted_crossings(scene, out.x) == 0
