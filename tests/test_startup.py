"""Start-up: lazy imports (the CLI without JAX) and the persistent compilation cache.

Configuration is process-wide and fixed when JAX is imported, so most checks run in a
fresh interpreter with a chosen environment.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import shelljax
from shelljax import _config, cli

ROOT = Path(__file__).resolve().parents[1]

# prints the JAX settings after a small compilation in the child process
PROBE = """
import json, sys
{imports}
import jax, jax.numpy as jnp
jax.jit(lambda v: jnp.sin(v) * 2.0)(jnp.arange(3.0)).block_until_ready()
print(json.dumps({{
    "x64": bool(jax.config.jax_enable_x64),
    "dir": jax.config.jax_compilation_cache_dir,
    "min_time": jax.config.jax_persistent_cache_min_compile_time_secs,
    "min_size": jax.config.jax_persistent_cache_min_entry_size_bytes,
    "dtype": str(jnp.asarray(1.0).dtype),
}}))
"""

_KEYS = (
    _config.CACHE_ENV,
    _config.NO_CACHE_ENV,
    "XDG_CACHE_HOME",
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_ENABLE_X64",
)


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k not in _KEYS}
    full["PYTHONPATH"] = os.pathsep.join([str(ROOT), full.get("PYTHONPATH", "")])
    full.update(env)
    return subprocess.run(
        [sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120
    )


def _probe(imports: str = "import shelljax", **env: str) -> dict:
    out = _run(PROBE.format(imports=imports), **env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _entries(path: Path) -> list[Path]:
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


# ------------------------------------------------------------------ cache directory
def test_cache_dir_from_environment(monkeypatch, tmp_path):
    for k in _KEYS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert _config.cache_dir() == tmp_path / "home" / ".cache" / "shelljax" / "jax"
        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
        assert _config.cache_dir() == tmp_path / "xdg" / "shelljax" / "jax"
        monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # ignored, as the spec says
        assert _config.cache_dir() == tmp_path / "home" / ".cache" / "shelljax" / "jax"
    monkeypatch.setenv(_config.CACHE_ENV, str(tmp_path / "mine"))
    assert _config.cache_dir() == tmp_path / "mine"
    monkeypatch.setenv(_config.NO_CACHE_ENV, "0")
    assert _config.cache_dir() == tmp_path / "mine"
    monkeypatch.setenv(_config.NO_CACHE_ENV, "1")
    assert _config.cache_dir() is None
    monkeypatch.delenv(_config.NO_CACHE_ENV)
    monkeypatch.setenv(_config.CACHE_ENV, "")
    assert _config.cache_dir() is None


def test_cache_is_written_to_the_configured_directory_and_reused(tmp_path):
    cache = tmp_path / "cache"
    first = _probe(**{_config.CACHE_ENV: str(cache)})
    assert first["dir"] == str(cache)
    assert first["min_time"] == 0.0 and first["min_size"] == -1
    assert first["x64"] and first["dtype"] == "float64"
    written = _entries(cache)
    assert written  # even a tiny kernel is cached (JAX's default keeps only >= 1 s)
    _probe(**{_config.CACHE_ENV: str(cache)})
    assert sorted(_entries(cache)) == sorted(written)  # the second process only read


def test_default_cache_is_under_the_user_cache(tmp_path):
    got = _probe(XDG_CACHE_HOME=str(tmp_path), HOME=str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert got["dir"] == str(tmp_path / "shelljax" / "jax")
        assert _entries(tmp_path / "shelljax" / "jax")
    else:
        assert got["dir"] == str(_config._user_cache_base() / "shelljax" / "jax")


@pytest.mark.parametrize("env", [{_config.CACHE_ENV: ""}, {_config.NO_CACHE_ENV: "1"}])
def test_cache_off_switches(tmp_path, env):
    got = _probe(XDG_CACHE_HOME=str(tmp_path), **env)
    assert got["dir"] is None and got["x64"]
    assert _entries(tmp_path) == []


def test_users_own_jax_cache_is_left_alone(tmp_path):
    got = _probe(
        JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax"),
        **{_config.CACHE_ENV: str(tmp_path / "shelljax")},
    )
    assert got["dir"] == str(tmp_path / "jax")
    assert got["min_time"] == 1.0  # JAX's own threshold, not shelljax's
    assert not (tmp_path / "shelljax").exists()
    # set in code before shelljax first touches JAX
    set_first = "import jax\njax.config.update('jax_compilation_cache_dir', {!r})\nimport shelljax"
    got = _probe(
        set_first.format(str(tmp_path / "code")),
        **{_config.CACHE_ENV: str(tmp_path / "shelljax")},
    )
    assert got["dir"] == str(tmp_path / "code")
    assert not (tmp_path / "shelljax").exists()
    # a threshold set for JAX is kept while shelljax picks the directory
    got = _probe(
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="5",
        **{_config.CACHE_ENV: str(tmp_path / "sj")},
    )
    assert got["dir"] == str(tmp_path / "sj") and got["min_time"] == 5.0


def test_unusable_cache_directory_warns_and_runs_without(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    out = _run(PROBE.format(imports="import shelljax"), **{_config.CACHE_ENV: str(blocker / "c")})
    assert out.returncode == 0, out.stderr
    assert "compilation cache off" in out.stderr and _config.CACHE_ENV in out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1])["dir"] is None


def test_float64_whichever_is_imported_first():
    env = {_config.CACHE_ENV: ""}
    # (shelljax first, JAX after: the other probes)
    assert _probe("import jax\nimport shelljax", **env)["dtype"] == "float64"
    assert _probe("from shelljax.elements import membrane", **env)["dtype"] == "float64"


# ------------------------------------------------------------------ lazy imports
def test_cli_import_and_help_do_not_import_jax():
    code = (
        "import sys\n"
        "import shelljax.cli\n"
        "assert 'jax' not in sys.modules, 'import shelljax.cli imported jax'\n"
        "try:\n"
        "    shelljax.cli.main(['--help'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        "try:\n"
        "    shelljax.cli.main(['demo', '--help'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib', 'scipy'))\n"
        "assert not heavy, heavy\n"
        "print('ok')\n"
    )
    out = _run(code, **{_config.CACHE_ENV: ""})
    assert out.returncode == 0, out.stderr
    assert "usage: shelljax" in out.stdout and "tube" in out.stdout and "ok" in out.stdout


def test_shelljax_help_command_runs():
    out = subprocess.run(
        [sys.executable, "-m", "shelljax.cli", "--help"],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    for cmd in ("demo", "run", "export-template", "edit"):
        assert cmd in out.stdout


def test_cli_demo_names_match_the_demos():
    from shelljax.demos import DEMOS

    assert tuple(sorted(DEMOS)) == cli.DEMO_NAMES


@pytest.mark.parametrize("name", shelljax.__all__)
def test_every_public_name_imports(name):
    namespace: dict = {}
    exec(f"from shelljax import {name}", namespace)
    assert namespace[name] is getattr(shelljax, name)
    assert name in dir(shelljax)


def test_star_import_and_submodule_attributes():
    namespace: dict = {}
    exec("from shelljax import *", namespace)
    assert set(shelljax.__all__) <= set(namespace)
    assert shelljax.newton.newton is not None  # submodules load on attribute access
    assert shelljax.io.load_with_options is not None
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = shelljax.no_such_name


def test_cache_entries_are_written_whole_or_not_at_all(tmp_path, monkeypatch):
    """A process killed mid-write must not leave a truncated entry (XLA aborts on it)."""
    import jax  # noqa: F401  (shelljax configures JAX on import)
    from jax._src import lru_cache

    from shelljax import fileio

    assert getattr(lru_cache.LRUCache.put, "_shelljax_atomic", False)
    cache = lru_cache.LRUCache(str(tmp_path), max_size=-1)
    cache.put("whole", b"\x00entry" * 1000)
    assert cache.get("whole") == b"\x00entry" * 1000

    def interrupted(path, data):
        raise KeyboardInterrupt  # the write stops before the entry is in place

    monkeypatch.setattr(fileio, "atomic_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        cache.put("cut", b"partial")
    assert cache.get("cut") is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["whole-cache"]
