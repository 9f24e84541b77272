"""``sensectl.results.atomic_output``: the file mode, the untouched umask, the folder fsync."""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from sensectl import results


@pytest.fixture
def umask() -> Iterator[int]:
    """A umask other than the usual 0o022 for the test (restored after)."""
    previous = os.umask(0o027)
    try:
        yield 0o027
    finally:
        os.umask(previous)


def test_written_file_has_the_ordinary_mode_and_the_umask_is_never_touched(
    tmp_path: Path, umask: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_umask(mask: int) -> int:
        raise AssertionError("atomic_output must not call os.umask (process-wide, racy)")

    monkeypatch.setattr(os, "umask", no_umask)
    target = tmp_path / "sub" / "data.json"
    results.atomic_write_json(target, {"a": 1.0})
    results.atomic_write_bytes(tmp_path / "data.bin", b"xyz")
    monkeypatch.undo()
    assert os.umask(umask) == umask  # still the test's umask
    for path in (target, tmp_path / "data.bin"):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask == 0o640
    assert (tmp_path / "data.bin").read_bytes() == b"xyz"


def test_threads_writing_at_once_all_get_the_ordinary_mode(tmp_path: Path) -> None:
    mask = os.umask(0o022)
    os.umask(mask)
    paths = [tmp_path / f"f{k}.bin" for k in range(16)]
    threads = [threading.Thread(target=results.atomic_write_bytes, args=(p, b"x" * 1000))
               for p in paths]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert os.umask(mask) == mask
    assert {p.stat().st_mode & 0o777 for p in paths} == {0o666 & ~mask}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_temporary_is_unique_hidden_and_matches_the_stale_pattern(tmp_path: Path) -> None:
    target = tmp_path / results.MANIFEST
    with results.atomic_output(target) as one, results.atomic_output(target) as two:
        assert one != two and one.parent == two.parent == tmp_path
        assert one in tmp_path.glob(f".{results.MANIFEST}.*.tmp")  # what a resume removes
        one.write_text("1")
        two.write_text("2")
    assert target.read_text() == "1"  # the last rename wins
    assert [p.name for p in tmp_path.iterdir()] == [results.MANIFEST]


def test_a_failed_write_leaves_the_target_as_it_was(tmp_path: Path) -> None:
    target = tmp_path / "data.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), results.atomic_output(target) as tmp:
        tmp.write_bytes(b"new, half written")
        raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["data.bin"]


def _identity(fd: int) -> tuple[int, int]:
    st = os.fstat(fd)
    return st.st_dev, st.st_ino


def _identity_of(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_dev, st.st_ino


def test_the_folder_is_fsynced_after_the_rename(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events: list[tuple[str, object]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append(("fsync", _identity(fd)))
        real_fsync(fd)

    def replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        events.append(("replace", Path(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    target = tmp_path / "run" / "summary.json"
    results.atomic_write_json(target, {"status": "ok"})
    monkeypatch.undo()
    assert events == [
        ("fsync", _identity_of(target)),  # the data (the same inode, renamed)
        ("replace", target),
        ("fsync", _identity_of(target.parent)),  # then the folder holding the new name
    ]


@pytest.mark.parametrize("code", [errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP])
def test_file_systems_that_cannot_sync_folders_are_tolerated(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int
) -> None:
    folder = _identity_of(tmp_path)
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if _identity(fd) == folder:
            raise OSError(code, os.strerror(code))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    results.atomic_write_bytes(tmp_path / "data.bin", b"xyz")
    assert (tmp_path / "data.bin").read_bytes() == b"xyz"


def test_other_folder_fsync_errors_are_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _identity_of(tmp_path)
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if _identity(fd) == folder:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError, match="Input/output error"):
        results.atomic_write_bytes(tmp_path / "data.bin", b"xyz")
