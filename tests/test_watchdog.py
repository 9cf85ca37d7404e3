"""The suite's hang watchdog (pytest's faulthandler settings in pyproject.toml) ends a run stuck out
of pytest-timeout's reach, with every thread's stack."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

STUCK = """
import signal, time

def test_stuck():
    signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGALRM])  # as a native library may hold it
    time.sleep(120)

def test_after():
    pass
"""


def _pytest(cwd: Path, config: pytest.Config, hang_s: str, *args: str) -> subprocess.CompletedProcess:
    """A pytest run in ``cwd`` with the suite's watchdog settings, its limit shortened to ``hang_s``."""
    exit_on = "true" if config.getini("faulthandler_exit_on_timeout") else "false"
    opts = ["-o", f"faulthandler_timeout={hang_s}", "-o", f"faulthandler_exit_on_timeout={exit_on}"]
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *opts, *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=100)


def test_the_watchdog_outlasts_pytest_timeout(pytestconfig):
    """A test Python can interrupt fails alone at pytest-timeout's limit; only a stuck one ends the run."""
    assert float(pytestconfig.getini("faulthandler_timeout")) > float(pytestconfig.getini("timeout"))


def test_a_stuck_test_ends_the_run_with_its_stack(tmp_path, pytestconfig):
    (tmp_path / "test_stuck.py").write_text(STUCK)
    r = _pytest(tmp_path, pytestconfig, "3", "-o", "timeout=1", "test_stuck.py")  # pytest-timeout cannot fire
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Timeout (0:00:03)!" in r.stderr, r.stderr[-3000:]
    assert 'test_stuck.py", line 6 in test_stuck' in r.stderr, r.stderr[-3000:]
    assert "test_after" not in r.stdout  # the run ended there


def test_each_test_gets_its_own_limit(tmp_path, pytestconfig):
    """Three 1.5 s tests under a 3 s limit: the limit is per test (re-armed), not per run."""
    quick = "import time\n" + "".join(f"\ndef test_{n}():\n    time.sleep(1.5)\n" for n in "abc")
    (tmp_path / "test_quick.py").write_text(quick)
    r = _pytest(tmp_path, pytestconfig, "3", "test_quick.py")
    assert r.returncode == 0 and "3 passed" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
