"""Atomic outputs: every stage writes into a temp dir beside its output and renames on success.

A crash, Ctrl-C or validation error therefore never leaves a half-written dataset or artifact
that a later stage could mistake for a finished one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from hsr_curate.errors import HsrError


def check_writable(out: Path, overwrite: bool) -> None:
    out = Path(out)
    if out.exists() and not overwrite:
        raise HsrError(f"{out}: output exists (pass --overwrite to replace it)")


@contextlib.contextmanager
def atomic_dir(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield an empty temp dir next to ``out``; rename it to ``out`` when the block succeeds."""
    out = Path(out)
    check_writable(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        trash = out.parent / f".{out.name}.old-{os.getpid()}"
        out.rename(trash)
        tmp.rename(out)
        shutil.rmtree(trash, ignore_errors=True) if trash.is_dir() else trash.unlink()
    else:
        tmp.rename(out)


@contextlib.contextmanager
def atomic_file(out: str | Path, overwrite: bool = True, mode: str = "w") -> Iterator[Path]:
    """Yield a temp path next to ``out``; ``os.replace`` it onto ``out`` on success."""
    out = Path(out)
    if not overwrite:
        check_writable(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.tmp-", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, out)


def write_text_atomic(out: str | Path, text: str) -> None:
    with atomic_file(out) as tmp:
        tmp.write_text(text)
