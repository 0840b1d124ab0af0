"""JAX set-up for shelljax: float64 and a persistent compilation cache.

Importing :mod:`shelljax` does not import JAX (so ``shelljax --help`` starts in a
fraction of a second); :func:`configure` applies the set-up to JAX as soon as JAX is
imported — at once if it already is, else right after ``import jax`` finishes, from a
one-shot import hook — so it is in place before anything compiles, whichever module
(shelljax's or the user's) imports JAX first.

The set-up:

* ``jax_enable_x64``: shelljax computes in float64.
* JAX's persistent compilation cache in :func:`cache_dir`, with the thresholds lowered
  so that every kernel is written (the defaults keep only compilations over 1 s; here
  most of a solve's start-up is many smaller ones). A second process then loads the
  compiled kernels instead of compiling them again. Environment variables:

  - ``SHELLJAX_CACHE_DIR=DIR``: cache in DIR; ``SHELLJAX_CACHE_DIR=""`` turns it off.
  - ``SHELLJAX_NO_CACHE=1``: turns it off.

  A cache directory configured for JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
  ``jax.config.update("jax_compilation_cache_dir", ...)`` before shelljax first
  configures JAX) is left alone, thresholds included. The directory may be deleted at
  any time; it is rebuilt as kernels compile.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import sys
import warnings
from pathlib import Path

__all__ = ["CACHE_ENV", "NO_CACHE_ENV", "cache_dir", "configure"]

CACHE_ENV = "SHELLJAX_CACHE_DIR"
NO_CACHE_ENV = "SHELLJAX_NO_CACHE"

# JAX's own threshold variables: a user who sets one keeps it
_JAX_THRESHOLDS = {
    "jax_persistent_cache_min_compile_time_secs": 0.0,  # cache every compilation
    "jax_persistent_cache_min_entry_size_bytes": -1,  # of any size
}


def _user_cache_base() -> Path:
    """The platform's per-user cache directory."""
    if sys.platform == "win32":
        local = os.environ.get("LOCALAPPDATA")
        if local:
            return Path(local)
    elif sys.platform == "darwin":
        return Path.home() / "Library" / "Caches"
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):  # the XDG spec ignores relative paths
        return Path(xdg)
    return Path.home() / ".cache"


def cache_dir() -> Path | None:
    """Directory for JAX's compilation cache from the environment, or None when off.

    ``$SHELLJAX_CACHE_DIR`` if set (empty: off), else ``<user cache>/shelljax/jax``
    (``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux); None if ``$SHELLJAX_NO_CACHE`` is
    set to anything but ``""``/``0``.
    """
    if os.environ.get(NO_CACHE_ENV, "").strip() not in ("", "0"):
        return None
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return Path(value).expanduser() if value.strip() else None
    return _user_cache_base() / "shelljax" / "jax"


def _apply(jax) -> None:
    jax.config.update("jax_enable_x64", True)
    if jax.config.jax_compilation_cache_dir is not None:  # the user's own cache
        return
    path = cache_dir()
    if path is None:
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # e.g. a read-only home: run without the cache
        warnings.warn(
            f"shelljax: compilation cache off, cannot create {path} ({err}); "
            f"set {CACHE_ENV} to a writable directory or {NO_CACHE_ENV}=1",
            RuntimeWarning,
            stacklevel=2,
        )
        return
    jax.config.update("jax_compilation_cache_dir", str(path))
    for name, value in _JAX_THRESHOLDS.items():
        if name.upper() not in os.environ:
            jax.config.update(name, value)
    _atomic_cache_writes()


def _atomic_cache_writes() -> None:
    """Make JAX's cache entries appear whole or not at all.

    Without a size limit JAX writes an entry with a plain ``write_bytes``: a process
    killed mid-write (a sweep worker stopped by Dask, Ctrl-C) leaves a truncated entry,
    and every later process that reads it aborts in XLA's deserialiser (seen in this
    suite: ``Fatal Python error: Aborted`` in ``get_executable_and_time``). Entries go
    through :func:`shelljax.fileio.atomic_write` instead. JAX's own code runs unchanged
    when it keeps a size limit (then it locks) or its cache class is not the one known.
    """
    try:
        from jax._src import lru_cache
    except ImportError:  # pragma: no cover - another JAX layout
        return
    cls = getattr(lru_cache, "LRUCache", None)
    suffix = getattr(lru_cache, "_CACHE_SUFFIX", None)
    put = getattr(cls, "put", None)
    if put is None or suffix is None or getattr(put, "_shelljax_atomic", False):
        return

    def atomic_put(self, key: str, value: bytes) -> None:
        if getattr(self, "eviction_enabled", True) or not key:
            return put(self, key, value)
        path = self.path / f"{key}{suffix}"
        if not path.exists():
            from .fileio import atomic_write

            atomic_write(path, value)

    atomic_put._shelljax_atomic = True
    cls.put = atomic_put


class _AfterJaxImport(importlib.abc.MetaPathFinder):
    """Finds ``jax`` as usual and runs :func:`_apply` once its module has executed."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "jax":
            return None
        _remove_hook()  # one shot; also keeps the lookup below from finding this hook
        spec = importlib.util.find_spec("jax")
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec  # an unusual loader: shelljax.__getattr__ configures JAX on use
        run = loader.exec_module

        def exec_module(module):
            run(module)
            _apply(module)

        loader.exec_module = exec_module  # this spec's own loader instance
        return spec


_hook: _AfterJaxImport | None = None


def _remove_hook() -> None:
    global _hook
    if _hook is not None and _hook in sys.meta_path:
        sys.meta_path.remove(_hook)
    _hook = None


def configure() -> None:
    """Apply shelljax's JAX set-up now if JAX is imported, else right after it is."""
    global _hook
    jax = sys.modules.get("jax")
    if jax is not None and hasattr(jax, "config"):
        _remove_hook()
        _apply(jax)
    elif _hook is None:
        _hook = _AfterJaxImport()
        sys.meta_path.insert(0, _hook)
