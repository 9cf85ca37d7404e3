"""Atomic outputs: every stage writes into a temp dir beside its output and renames on success.

A crash, Ctrl-C or validation error therefore never leaves a half-written dataset or artifact
that a later stage could mistake for a finished one. Beyond the rename, an output

- is locked while it is being written (``.NAME.lock`` beside it, ``flock``): a second writer to
  the same ``--out`` is refused instead of silently replacing the first one's result;
- never replaces an output that appeared while the run was working, unless ``overwrite``
  (``renameat2(RENAME_NOREPLACE)``; with ``overwrite`` the swap is ``RENAME_EXCHANGE``, so the
  old output is never missing, even for an instant);
- is staged in ``.NAME.tmp-<pid>-<host>-<random>``: a run killed with SIGKILL leaves that behind,
  and the next run into the same output removes every temp dir whose process is dead;
- gets the permissions the umask gives (``mkdtemp``/``mkstemp`` would make it 0700/0600, which
  other users of a shared filesystem cannot read);
- is never an input of the same run, nor a parent of one (``--overwrite`` would delete it), nor
  inside one (it would edit it).

Interrupted writes are recorded (:func:`interrupt_note`) so the CLI can say whether the old
output was kept.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import os
import re
import secrets
import shutil
import socket
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from hsr_curate.errors import HsrError

_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_HOST = re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"
_TEMP_RE = re.compile(r"\.(?:tmp|old)-(\d+)-([A-Za-z0-9]*)-")
_held_locks: dict[Path, int] = {}
_aborted: list[tuple[Path, bool]] = []  # (output, existed before) of writes cut short by an interrupt
_installed: list[Path] = []  # outputs this process finished (exclusive, not inside another's temp dir)
_staging: list[Path] = []  # temp dirs being filled now (an output inside one is not finished)
_resumable: list[Path] = []  # dirs an interrupted run leaves on purpose (a cache its rerun resumes from)


# ---- checks ---------------------------------------------------------------------------------------
def check_not_input(out: str | Path, inputs: Iterable[str | Path | None] = ()) -> None:
    """Refuse an output that is, contains or is inside one of the run's inputs (local paths only).

    ``--overwrite`` replaces the whole output, so one that contains an input deletes it; one inside
    an input (``--out data/prior/meta/skills``, ``--out retrieved/d_lang``) edits it, and stages
    never edit their inputs.
    """
    o = Path(out).expanduser().resolve()
    for inp in inputs:
        if inp is None:
            continue
        p = Path(inp).expanduser()
        if not p.exists():  # a Hub repo id, or an input that is checked elsewhere
            continue
        p = p.resolve()
        what = "is" if p == o else "contains" if o in p.parents else "is inside" if p in o.parents else ""
        if what:
            raise HsrError(f"{out}: output {what} the input {inp}; choose another --out")


def check_writable(out: str | Path, overwrite: bool, inputs: Iterable[str | Path | None] = ()) -> None:
    """An output may be written: not an input, and absent unless ``overwrite``."""
    out = Path(out)
    check_not_input(out, inputs)
    if out.exists() and not overwrite:
        raise HsrError(f"{out}: output exists (pass --overwrite to replace it)")


# ---- temp names and stale leftovers ---------------------------------------------------------------
def _temp_name(out: Path, kind: str = "tmp") -> Path:
    return out.parent / f".{out.name}.{kind}-{os.getpid()}-{_HOST}-{secrets.token_hex(4)}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale(out: str | Path) -> list[Path]:
    """Remove ``.NAME.tmp-*`` / ``.NAME.old-*`` left beside ``out`` by dead processes of this host."""
    out = Path(out)
    removed: list[Path] = []
    if not out.parent.is_dir():
        return removed
    prefix = f".{out.name}."
    for p in out.parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        m = _TEMP_RE.match(p.name[len(prefix) - 1 :])
        if not m or m.group(2) != _HOST or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            removed.append(p)
    return removed


# ---- locking --------------------------------------------------------------------------------------
def lock_path(out: str | Path) -> Path:
    out = Path(out)
    return out.parent / f".{out.name}.lock"


@contextlib.contextmanager
def output_lock(out: str | Path, wait: Callable[[str], None] | None = None) -> Iterator[None]:
    """Hold ``.NAME.lock`` beside ``out`` for the block; another holder means HsrError.

    With ``wait`` (a cache entry that one run should compute and the others then read), another
    holder is waited for instead: ``wait`` is called once with the holder's line, then the lock is
    taken when it is free. Re-entrant within a process (a stage may hold it for its whole run and
    still use :func:`atomic_dir` inside). The file is removed on release; a lock taken on a file
    that was meanwhile removed is retried, so unlinking cannot let two writers in.
    """
    import fcntl

    key = Path(out).expanduser().absolute()
    if key in _held_locks:
        yield
        return
    path = lock_path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    told = False
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
            if wait is None:
                os.close(fd)
                raise HsrError(
                    f"{out}: another run is writing this output ({path}: {holder or 'locked'}); "
                    "wait for it or choose another --out"
                ) from None
            if not told:
                wait(holder or "locked")
                told = True
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)  # Ctrl-C here raises KeyboardInterrupt: the fd is closed
            except BaseException:
                os.close(fd)
                raise
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
    _held_locks[key] = fd
    try:
        yield
    finally:
        del _held_locks[key]
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


# ---- renames --------------------------------------------------------------------------------------
@functools.cache
def _libc_renameat2():
    return getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """Linux ``renameat2``; False where the libc or the filesystem lacks it (caller falls back)."""
    fn = _libc_renameat2()
    if fn is None:
        return False
    rc = fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), ctypes.c_uint(flags))
    if rc == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(e, os.strerror(e), str(dst))


def _appeared(out: Path) -> HsrError:
    return HsrError(f"{out}: output appeared while this run was writing it (pass --overwrite to replace it)")


def _install(tmp: Path, out: Path, overwrite: bool) -> None:
    """Move ``tmp`` onto ``out``: refuse an existing ``out`` unless ``overwrite``, then swap."""
    if not overwrite:
        try:
            if _renameat2(tmp, out, _RENAME_NOREPLACE):
                return
        except FileExistsError as e:
            raise _appeared(out) from e
        if out.exists() or out.is_symlink():  # fallback: the lock keeps our own writers out
            raise _appeared(out)
        os.rename(tmp, out)
        return
    if not (out.exists() or out.is_symlink()):
        os.rename(tmp, out)
        return
    if tmp.is_dir() == out.is_dir() and _renameat2(tmp, out, _RENAME_EXCHANGE):
        old = tmp  # after the exchange the temp name holds the old output
    else:
        old = _temp_name(out, "old")
        os.rename(out, old)
        os.rename(tmp, out)
    shutil.rmtree(old) if old.is_dir() and not old.is_symlink() else old.unlink()


# ---- the writers ----------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_dir(
    out: str | Path,
    overwrite: bool = False,
    inputs: Iterable[str | Path | None] = (),
    exclusive: bool = True,
) -> Iterator[Path]:
    """Yield an empty temp dir next to ``out``; move it onto ``out`` when the block succeeds.

    ``exclusive`` (outputs) holds the output lock; cache entries, which several processes may
    write at once with the same content, pass False (:func:`atomic_cache_dir`) and keep
    last-writer-wins.
    """
    out = Path(out)
    check_writable(out, overwrite, inputs)
    out.parent.mkdir(parents=True, exist_ok=True)
    with output_lock(out) if exclusive else contextlib.nullcontext():
        remove_stale(out)
        existed = out.exists()
        if existed and not overwrite:
            raise _appeared(out)
        tmp = _temp_name(out)
        os.mkdir(tmp)  # mode 0o777 & ~umask, unlike mkdtemp's 0700
        _staging.append(tmp)
        try:
            yield tmp
            _staging.remove(tmp)
            _install(tmp, out, overwrite)
            if exclusive and not any(s in out.parents for s in _staging):
                _installed.append(out)
        except BaseException as e:
            if tmp in _staging:
                _staging.remove(tmp)
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(e, KeyboardInterrupt):
                _aborted.append((out, existed))
            raise


@contextlib.contextmanager
def atomic_cache_dir(entry: str | Path) -> Iterator[Path]:
    """:func:`atomic_dir` for an entry of the shared cache (an encoder, a scoring policy).

    Two runs on one prior (two terminals, the Ray engine's workers) may finish the same entry at
    once, with the same content: the cache is last-writer-wins, never locked, so neither fails with
    another run's lock on a path that is not its ``--out``.
    """
    with atomic_dir(entry, overwrite=True, exclusive=False) as tmp:
        yield tmp


@contextlib.contextmanager
def atomic_file(out: str | Path, overwrite: bool = True, mode: str = "w") -> Iterator[Path]:
    """Yield a temp path next to ``out``; move it onto ``out`` on success.

    Without ``overwrite`` the move refuses a file that appeared meanwhile (``link`` + ``unlink``).
    """
    out = Path(out)
    if not overwrite:
        check_writable(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(out)
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # umask applies
    existed = out.exists()
    try:
        yield tmp
        if overwrite:
            os.replace(tmp, out)
        else:
            try:
                os.link(tmp, out)
            except FileExistsError as e:
                raise _appeared(out) from e
            tmp.unlink()
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, KeyboardInterrupt):
            _aborted.append((out, existed))
        raise


def write_text_atomic(out: str | Path, text: str, overwrite: bool = True) -> None:
    with atomic_file(out, overwrite=overwrite) as tmp:
        tmp.write_text(text)


def keep_resumable(path: str | Path) -> None:
    """Record that ``path`` is a cache dir this run fills step by step and an interrupt leaves as is
    (``bench --out``): the CLI's line then says it was kept, not "nothing written"."""
    _resumable.append(Path(path))


def reset_run_record() -> None:
    """Forget earlier runs' outputs (one CLI invocation = one record, also in-process)."""
    _aborted.clear()
    _installed.clear()
    _resumable.clear()


def interrupt_note() -> str:
    """What an interrupt did to this process's outputs, for the CLI's one line."""
    kept = [str(out) for out, existed in _aborted if existed]
    parts = [f"kept the old output ({', '.join(dict.fromkeys(kept))})"] if kept else []
    if _resumable:
        dirs = ", ".join(dict.fromkeys(map(str, _resumable)))
        parts.append(f"kept the resumable dir {dirs} (its finished steps: rerun the same command to resume)")
    note = "; ".join(parts) or "nothing written"
    # finished before the interrupt (a stage with several outputs); a resumable dir's are in it
    res = [r.absolute() for r in _resumable]
    done = [str(p) for p in _installed if not any(r in (p.absolute(), *p.absolute().parents) for r in res)]
    if done:
        note += f"; already written: {', '.join(dict.fromkeys(done))}"
    return note
