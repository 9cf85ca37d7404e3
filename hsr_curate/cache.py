"""Content-addressed cache shared by the stages (embeddings, encoders, finetunes).

Keys are hashes of the inputs' content and of the config, so a re-run with unchanged data and
settings reuses the artifact and a changed one never picks up a stale file.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def cache_root() -> Path:
    """``$HSR_CURATE_CACHE``, else ``$XDG_CACHE_HOME/hsr_curate``, else ``~/.cache/hsr_curate``."""
    env = os.environ.get("HSR_CURATE_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "hsr_curate"


def stable_hash(*parts: Any, length: int = 16) -> str:
    """sha256 over a canonical JSON of ``parts`` (dicts sorted; Paths and bytes handled)."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, bytes):
            h.update(p)
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b"\x00")
    return h.hexdigest()[:length]


def file_fingerprint(path: Path) -> list[tuple[str, int, int]]:
    """Cheap content fingerprint of a directory tree: (relative path, size, mtime_ns) of each file."""
    path = Path(path)
    items = []
    for f in sorted(path.rglob("*")):
        if f.is_file():
            st = f.stat()
            items.append((str(f.relative_to(path)), st.st_size, st.st_mtime_ns))
    return items


def dataset_files_key(root: str | Path) -> str:
    """A LeRobot dataset's metadata and data files as they are now (path, size, mtime): what a
    cached scoring policy was trained on, and what a ``--no-copy`` retrieval's frame ranges point
    into (``train`` warns when it changed since)."""
    root = Path(root)
    return stable_hash(file_fingerprint(root / "meta"), file_fingerprint(root / "data"))
