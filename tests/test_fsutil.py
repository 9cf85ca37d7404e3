"""Atomic outputs under concurrency, SIGKILL and shared filesystems (issue #14, items 3, 4, 7, 12)."""

from __future__ import annotations

import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hsr_curate import fsutil
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import atomic_dir, atomic_file, check_writable, write_text_atomic

HOLD = """
import sys, time
from pathlib import Path
from hsr_curate.fsutil import atomic_dir
with atomic_dir(sys.argv[1]) as tmp:
    (tmp / "x").write_text("child")
    Path(sys.argv[2]).write_text(str(tmp))
    time.sleep(120)
"""


def _hold(out: Path, marker: Path) -> subprocess.Popen:
    """A child process inside atomic_dir(out), writing its temp dir's path to ``marker``."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(marker)])
    for _ in range(300):
        if marker.exists() and marker.read_text():
            return p
        time.sleep(0.05)
    p.kill()
    raise AssertionError("child never entered atomic_dir")


def test_rename_refuses_an_output_that_appeared_meanwhile(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(HsrError, match="appeared while this run"), atomic_dir(out) as tmp:
        (tmp / "mine").write_text("2")
        out.mkdir()  # another run finished first
        (out / "theirs").write_text("1")
    assert sorted(p.name for p in out.iterdir()) == ["theirs"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temp dir, no lock left
    with atomic_dir(out, overwrite=True) as tmp:  # --overwrite replaces it
        (tmp / "mine").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["mine"]


def test_file_rename_refuses_a_file_that_appeared_meanwhile(tmp_path):
    f = tmp_path / "PLAN.json"
    with pytest.raises(HsrError, match="appeared"), atomic_file(f, overwrite=False) as tmp:
        tmp.write_text("mine")
        f.write_text("theirs")
    assert f.read_text() == "theirs" and sorted(p.name for p in tmp_path.iterdir()) == ["PLAN.json"]


def test_a_second_writer_to_the_same_out_is_refused(tmp_path):
    out, marker = tmp_path / "out", tmp_path / "marker"
    child = _hold(out, marker)
    try:
        assert (tmp_path / ".out.lock").is_file()
        with pytest.raises(HsrError, match="another run is writing"), atomic_dir(out, overwrite=True):
            pass
    finally:
        child.kill()
        child.wait()
    with atomic_dir(out) as tmp:  # the holder is gone: the lock is free again
        (tmp / "x").write_text("parent")
    assert (out / "x").read_text() == "parent"


def test_sigkill_leftovers_are_named_by_pid_and_removed_by_the_next_run(tmp_path):
    out, marker = tmp_path / "out", tmp_path / "marker"
    child = _hold(out, marker)
    tmp = Path(marker.read_text())
    assert f"-{child.pid}-" in tmp.name and tmp.name.startswith(".out.tmp-")
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert tmp.is_dir()  # SIGKILL runs no cleanup
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp.with_name(tmp.name.replace(f"-{child.pid}-", f"-{alive.pid}-"))
        live.mkdir()  # a live writer's temp dir (its pid runs) is never touched
        with atomic_dir(out) as new:
            assert f"-{os.getpid()}-" in new.name
            (new / "x").write_text("next")
        assert not tmp.exists() and live.is_dir()
    finally:
        alive.kill()
        alive.wait()
    assert (out / "x").read_text() == "next"


@pytest.mark.parametrize("mask", [0o022, 0o002])
def test_outputs_get_the_umask_permissions_not_0700(tmp_path, mask):
    old = os.umask(mask)
    try:
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "f").write_text("x")
        write_text_atomic(tmp_path / "PLAN.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "d").stat().st_mode) == 0o777 & ~mask
    assert stat.S_IMODE((tmp_path / "PLAN.json").stat().st_mode) == 0o666 & ~mask


def test_an_output_may_not_equal_or_contain_an_input(tmp_path):
    prior = tmp_path / "data" / "prior"
    prior.mkdir(parents=True)
    for out in (prior, tmp_path / "data", tmp_path):
        with pytest.raises(HsrError, match="input"):
            check_writable(out, overwrite=True, inputs=[prior])
        with pytest.raises(HsrError, match="input"), atomic_dir(out, overwrite=True, inputs=[prior]):
            pass
    assert prior.is_dir()
    check_writable(tmp_path / "data" / "retrieved", overwrite=True, inputs=[prior, "user/hub-id"])


def test_an_output_may_not_be_inside_an_input(tmp_path):
    """``--overwrite`` of an out inside an input (``--out data/prior/meta/skills``) edits the input."""
    prior = tmp_path / "data" / "prior"
    (prior / "meta").mkdir(parents=True)
    (prior / "meta" / "info.json").write_text("{}")
    for out in (prior / "meta", prior / "meta" / "skills", prior / "meta" / "info.json"):
        line = f"{out}: output is inside the input {prior}; choose another --out"
        with pytest.raises(HsrError, match=f"^{re.escape(line)}$"):
            check_writable(out, overwrite=True, inputs=[prior])
        with (
            pytest.raises(HsrError, match="is inside the input"),
            atomic_dir(out, overwrite=True, inputs=[prior]),
        ):
            pass
    assert sorted(p.name for p in (prior / "meta").iterdir()) == ["info.json"]
    check_writable(tmp_path / "data" / "prior_skills", overwrite=True, inputs=[prior])  # a sibling is fine


def test_interrupt_note_names_a_kept_resumable_dir(tmp_path):
    """bench's OUT is a cache its rerun resumes from: an interrupt keeps it, and the line must say so."""
    fsutil.reset_run_record()
    try:
        bench = tmp_path / "b"
        fsutil.keep_resumable(bench)
        with atomic_dir(bench / "data" / "prior") as tmp:  # a finished step inside it
            (tmp / "x").write_text("x")
        with atomic_dir(tmp_path / "elsewhere") as tmp:
            (tmp / "x").write_text("x")
        assert fsutil.interrupt_note() == (
            f"kept the resumable dir {bench} (its finished steps: rerun the same command to resume); "
            f"already written: {tmp_path / 'elsewhere'}"
        )
    finally:
        fsutil.reset_run_record()
    assert fsutil.interrupt_note() == "nothing written"


def test_the_cli_holds_the_out_lock_for_the_whole_command(tmp_path):
    """A second command into the same --out is refused at its start (e.g. two trainings sharing
    one checkpoint dir), not only when the first one renames its output."""
    from _helpers import invoke

    out, marker = tmp_path / "run", tmp_path / "marker"
    child = _hold(out, marker)
    try:
        res = invoke("train", "--target", str(tmp_path / "missing"), "--mode", "bc", "--out", str(out))
    finally:
        child.kill()
        child.wait()
    assert res.exit_code == 2 and "another run is writing" in res.stderr
    assert not (tmp_path / "run.partial").exists()
