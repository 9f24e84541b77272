"""Fixtures shared by the integration tests (their helpers are in ``cli_helpers``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_helpers import Tmpfs


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Tmpfs]:
    """Small tmpfs file systems for the test (root only; elsewhere the test skips), unmounted
    after it."""
    mounts = Tmpfs(tmp_path)
    try:
        yield mounts
    finally:
        mounts.unmount_all()


#: Seconds the interpreter may take to exit after the last test before it is stopped.
EXIT_PATIENCE = 120


def pytest_unconfigure(config: pytest.Config) -> None:
    """A thread or process a test left behind would make the interpreter's exit wait for it
    forever (a pool's manager thread once did): after :data:`EXIT_PATIENCE` seconds print every
    thread's stack and exit with status 1 instead of hanging CI."""
    import faulthandler

    faulthandler.dump_traceback_later(EXIT_PATIENCE, exit=True)
