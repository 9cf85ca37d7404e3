"""The suite's hang watchdog (``tests/_watchdog.py``) ends a run stuck out of pytest-timeout's reach."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent

STUCK = """
import signal, time

def test_stuck():
    signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGALRM])  # as a native library may hold it
    time.sleep(120)

def test_after():
    pass
"""


def _pytest(cwd: Path, hang_s: str, *args: str) -> subprocess.CompletedProcess:
    """A pytest run in ``cwd`` with only the watchdog loaded from this suite."""
    env = {**os.environ, "HSR_TEST_HANG_S": hang_s, "PYTHONPATH": str(HERE)}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "_watchdog", "-p", "no:cacheprovider", *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=100)


def test_a_stuck_test_ends_the_run_with_its_stack(tmp_path):
    (tmp_path / "test_stuck.py").write_text(STUCK)
    r = _pytest(tmp_path, "3", "-o", "timeout=1", "test_stuck.py")  # pytest-timeout cannot fire
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Timeout (0:00:03)!" in r.stderr, r.stderr[-3000:]
    assert 'test_stuck.py", line 6 in test_stuck' in r.stderr, r.stderr[-3000:]
    assert "test_after" not in r.stdout  # the run ended there


def test_each_test_gets_its_own_limit(tmp_path):
    """Three 1.5 s tests under a 3 s limit: the limit is per test (re-armed), not per run."""
    quick = "import time\n" + "".join(f"\ndef test_{n}():\n    time.sleep(1.5)\n" for n in "abc")
    (tmp_path / "test_quick.py").write_text(quick)
    r = _pytest(tmp_path, "3", "test_quick.py")
    assert r.returncode == 0 and "3 passed" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
