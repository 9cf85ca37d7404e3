"""A hang watchdog for the suite: a stuck test fails the run at once, with every thread's stack.

pytest-timeout (``timeout`` in pyproject.toml) fails a slow test by SIGALRM, which Python only
handles between bytecodes: a test stuck inside C code (a deadlocked lock in a native library, a
blocked syscall that is retried) is out of its reach, and such a run waits for CI's own time
limit and prints nothing. This plugin arms :func:`faulthandler.dump_traceback_later` around each
test, with its fixtures: its watchdog thread needs no GIL, so after ``HSR_TEST_HANG_S`` seconds
(default :data:`HANG_S`) it writes every thread's Python stack to the terminal's stderr and ends
the process with exit code 1.

``tests/conftest.py`` imports the hooks; ``-p _watchdog`` (with ``tests`` on ``sys.path``) loads it
alone.
"""

from __future__ import annotations

import faulthandler
import os

import pytest

#: seconds: above pytest-timeout's limit, so a test that Python can still interrupt fails there
#: (one failed test) and only a test stuck in C code gets here (the whole run ends)
HANG_S = 1200

_stderr = None


def pytest_configure(config: pytest.Config) -> None:
    """Keep a copy of the terminal's stderr: during a test, pytest captures file descriptor 2."""
    global _stderr
    if _stderr is None:
        _stderr = os.fdopen(os.dup(2), "w")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    limit = float(os.environ.get("HSR_TEST_HANG_S", HANG_S))
    if limit > 0 and _stderr is not None:
        faulthandler.dump_traceback_later(limit, exit=True, file=_stderr)
    try:
        return (yield)
    finally:
        faulthandler.cancel_dump_traceback_later()
