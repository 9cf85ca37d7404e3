"""``hsr-curate report``: compare where retrieval methods' frames come from (PNG + HTML)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.console import out, print_json


def report(
    runs: Annotated[
        list[Path], typer.Argument(help="retrieve OUT_DIRs (or parents of --all-tasks outputs).")
    ],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Report directory (default: RUN1/report).")
    ] = None,
    json_: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Distribution of retrieved frames over prior tasks per method, and per-subtask counts."""
    from hsr_curate.retrieve.report import write_report

    res = write_report(runs, out_dir or Path(runs[0]) / "report")
    if json_:
        print_json(res)
        return
    for r in res["precision"]:
        p = "n/a" if r["precision"] is None or r["precision"] != r["precision"] else f"{r['precision']:.3f}"
        out.print(f"{r['method']:>9}  {r['total_frames']:>7} frames  skill precision {p}  '{r['target']}'")
    out.print(f"report: {res['html']}")


def register(app: typer.Typer) -> None:
    app.command("report")(report)
