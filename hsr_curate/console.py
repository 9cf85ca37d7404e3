"""Terminal output shared by every verb: rich tables for people, ``--json`` for machines.

Human-readable output goes to stderr-free stdout via rich; in ``--json`` mode stdout carries exactly
one JSON document and progress bars/warnings go to stderr, so ``hsr-curate X --json | jq`` works.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False)

T = TypeVar("T")


def _default(o: Any) -> Any:
    if dataclasses.is_dataclass(o) and not isinstance(o, type):  # a stage's typed result
        return {f.name: getattr(o, f.name) for f in dataclasses.fields(o)}
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def dumps(obj: Any, indent: int | None = 2) -> str:
    return json.dumps(obj, default=_default, indent=indent)


def card_value(v: object) -> str:
    """A parameter as a card shows it: JSON (``null``, ``true``), not Python's ``None`` / ``True``,
    and safe inside a Markdown table cell."""
    text = v if isinstance(v, str) else json.dumps(v, default=str, sort_keys=True)
    return text.replace("|", "\\|").replace("`", "'")


def print_json(obj: Any) -> None:
    """``--json``: one document on stdout. A stage's result dataclass prints field by field (Paths
    as str), so the verb's JSON is the object the stage function returned."""
    sys.stdout.write(dumps(obj) + "\n")
    sys.stdout.flush()


def duration(seconds: float) -> str:
    """``~40 s`` / ``~12 min``: an estimate, rounded as one."""
    return f"~{seconds:.0f} s" if seconds < 90 else f"~{seconds / 60:.0f} min"


def warn(msg: str) -> None:
    err.print(f"[yellow]warning:[/yellow] {msg}")


def info(msg: str) -> None:
    err.print(msg)


@contextmanager
def progress(transient: bool = True) -> Iterator[Progress]:
    """A rich progress bar on stderr (so ``--json`` stdout stays clean)."""
    p = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[status]}"),
        console=err,
        transient=transient,
        disable=not err.is_terminal and not _force_progress(),
    )
    with p:
        yield p


def _force_progress() -> bool:
    import os

    return os.environ.get("HSR_CURATE_PROGRESS", "") == "1"


def track[T](items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with progress() as p:
        task = p.add_task(description, total=total, status="")
        for item in items:
            yield item
            p.advance(task)
