"""Atomic writes: content, the usual file mode, no process-wide umask change (files other
threads create meanwhile keep their mode), no temporary files left behind."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from mirascene.formats import atomic as mio


@pytest.fixture
def umask_022():
    old = os.umask(0o022)  # the test's own setting, so that 0o666 and the default differ
    try:
        yield 0o644
    finally:
        os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_write_replaces_content_and_leaves_no_temporary_file(tmp_path, umask_022):
    target = tmp_path / "sub" / "out.json"
    mio.write_text_atomic(target, "first")
    mio.write_text_atomic(target, "zweite \u00e9tape")
    assert target.read_text(encoding="utf-8") == "zweite \u00e9tape"
    assert [p.name for p in target.parent.iterdir()] == ["out.json"]
    assert _mode(target) == umask_022


def test_the_umask_is_never_touched(tmp_path, umask_022, monkeypatch):
    def no_umask(mask):
        raise AssertionError("os.umask called")

    monkeypatch.setattr(os, "umask", no_umask)
    mio.write_bytes_atomic(tmp_path / "a.bin", b"\x00\x01")
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert _mode(tmp_path / "a.bin") == umask_022


def test_a_failed_write_removes_its_temporary_file(tmp_path, monkeypatch):
    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        mio.write_bytes_atomic(tmp_path / "x.bin", b"data")
    assert list(tmp_path.iterdir()) == []


def test_concurrent_writes_keep_the_default_mode(tmp_path, umask_022):
    """Writers and a thread creating plain files run at once: every file gets 0o666 less the
    umask. (The race of a umask set to 0 around each write needs two cores at once to show;
    :func:`test_the_umask_is_never_touched` rules it out deterministically.)"""
    rounds, writers = 200, 3
    errors: list[BaseException] = []
    start = threading.Barrier(writers + 1)

    def write(k: int) -> None:
        try:
            start.wait()
            for i in range(rounds):
                mio.write_bytes_atomic(tmp_path / "atomic" / f"{k}_{i}.bin", b"x" * 64)
        except BaseException as err:  # reported in the main thread
            errors.append(err)

    def create_plain() -> None:
        start.wait()
        (tmp_path / "plain").mkdir()
        for i in range(rounds * writers):
            with open(tmp_path / "plain" / f"{i}.txt", "w") as f:
                f.write("y")

    threads = [threading.Thread(target=write, args=(k,)) for k in range(writers)]
    threads.append(threading.Thread(target=create_plain))
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    atomic = sorted((tmp_path / "atomic").iterdir())
    plain = sorted((tmp_path / "plain").iterdir())
    assert len(atomic) == rounds * writers and len(plain) == rounds * writers
    assert {p.name.endswith(".bin") for p in atomic} == {True}  # no temporary file left
    assert {_mode(p) for p in atomic} == {umask_022}
    assert {_mode(p) for p in plain} == {umask_022}
