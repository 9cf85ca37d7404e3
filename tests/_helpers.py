"""Test helpers (``from _helpers import invoke``: the root conftest puts ``tests/`` on ``sys.path``).

``invoke`` runs the CLI in-process — importing torch + lerobot costs 10+ s per subprocess on a
2-core machine, so tests call verbs here and keep real subprocess runs for the console script itself.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass


@dataclass
class CliResult:
    exit_code: int
    stdout: str
    stderr: str


def invoke(*args: str) -> CliResult:
    """Run ``hsr-curate ARGS`` in this process; return exit code and captured output."""
    from hsr_curate.cli import main

    o, e = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        try:
            main(list(args))
        except SystemExit as ex:
            code = ex.code if isinstance(ex.code, int) else (0 if ex.code is None else 1)
    return CliResult(code, o.getvalue(), e.getvalue())


class FlakyJob:
    """An engine job that fails the first call per item (a marker file records it), then returns
    ``item * 10``: a transient worker fault, for testing retries on any engine. Ray workers cannot
    import the tests tree, so the Ray tests ship this module by value (``register_pickle_by_value``)."""

    def __init__(self, root) -> None:
        from pathlib import Path

        self.root = Path(root)

    def __call__(self, item: int) -> int:
        marker = self.root / f"seen-{item}"
        if not marker.exists():
            marker.write_text("1")
            raise RuntimeError(f"transient failure on {item}")
        return item * 10
