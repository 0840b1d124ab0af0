"""The atomic writer: plain-open permissions, old file kept on failure, no temp files left."""

import os

import pytest

import shelljax as sj
from shelljax.fileio import atomic_write
from shelljax.fold import write_fold
from shelljax.template import export_template


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def _mode(p) -> int:
    return p.stat().st_mode & 0o777


def test_text_bytes_and_function_writes(tmp_path, umask_022):
    p = atomic_write(tmp_path / "sub" / "a.txt", "héllo")
    assert p.read_bytes() == "héllo".encode() and _mode(p) == 0o644
    assert atomic_write(p, b"\x00\x01").read_bytes() == b"\x00\x01"
    atomic_write(p, lambda tmp: open(tmp, "w").write("via function"))
    assert p.read_text() == "via function" and _mode(p) == 0o644
    assert os.listdir(p.parent) == ["a.txt"]
    with pytest.raises(TypeError):
        atomic_write(p, 12)


def test_umask_is_honoured_and_a_replaced_file_keeps_its_mode(tmp_path):
    old = os.umask(0o077)
    try:
        p = atomic_write(tmp_path / "private.txt", "x")
    finally:
        os.umask(old)
    assert _mode(p) == 0o600
    q = tmp_path / "shared.txt"
    q.write_text("old")
    q.chmod(0o664)
    atomic_write(q, "new")
    assert q.read_text() == "new" and _mode(q) == 0o664


def test_a_failed_write_leaves_the_old_file(tmp_path):
    p = atomic_write(tmp_path / "keep.txt", "old content")

    def half_then_fail(tmp):
        with open(tmp, "w") as f:
            f.write("partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(p, half_then_fail)
    assert p.read_text() == "old content"
    assert os.listdir(tmp_path) == ["keep.txt"]
    (tmp_path / "dir").mkdir()
    with pytest.raises(OSError):  # the target is a folder: os.replace fails
        atomic_write(tmp_path / "dir", "x")
    assert sorted(os.listdir(tmp_path)) == ["dir", "keep.txt"]


def test_every_writer_gives_plain_open_permissions(tmp_path, umask_022):
    s = sj.Scene.rectangle(nx=2, ny=2)
    files = [
        sj.save(s, tmp_path / "s.json"),
        write_fold(s, tmp_path / "s.fold"),  # was 0600 (tempfile.mkstemp)
        *export_template(s, tmp_path / "t.svg"),
    ]
    for p in files:
        assert _mode(p) == 0o644, p.name
    assert sorted(os.listdir(tmp_path)) == ["s.fold", "s.json", "t.svg"]
