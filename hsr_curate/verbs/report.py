"""``hsr-curate report OUT [OUT ...]``: one self-contained HTML page of what retrieval picked and why."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.console import out, print_json
from hsr_curate.verbs._options import JsonOpt


def report(
    runs: Annotated[
        list[Path],
        typer.Argument(
            help="retrieve OUT dirs (or parents of --all-tasks outputs); several: one comparison page."
        ),
    ],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Report directory (default: OUT/report of the first OUT).")
    ] = None,
    ground_truth: Annotated[
        list[Path] | None,
        typer.Option(
            "--ground-truth",
            help="Benchmark skill labels (meta/hsr_sim.json, or a dataset root holding one; repeat for "
            "prior and target): adds skill precision / coverage, labelled as ground truth. "
            "Never read by default.",
        ),
    ] = None,
    prior: Annotated[
        Path | None, typer.Option("--prior", help="Prior dataset, if it moved since retrieve.")
    ] = None,
    target: Annotated[Path | None, typer.Option("--target", help="Target dataset, if it moved.")] = None,
    plan: Annotated[Path | None, typer.Option("--plan", help="PLAN.json, if it moved.")] = None,
    skills: Annotated[Path | None, typer.Option("--skills", help="Skills dir, if it moved.")] = None,
    mapping: Annotated[
        str | None, typer.Option("--mapping", help="Feature mapping (preset or YAML).")
    ] = None,
    camera: Annotated[
        str | None, typer.Option("--camera", help="Camera feature for thumbnails (default: the first).")
    ] = None,
    json_: JsonOpt = False,
) -> None:
    """Plan, skill map, retrieved episodes per subtask (thumbnails, kept frames, rerank cut),
    the target next to the retrieved data, and the methods side by side."""
    from hsr_curate.report import Inputs, build_report

    opts = Inputs(prior, target, plan, skills, mapping, camera, list(ground_truth or []))
    res = build_report(runs, out_dir or Path(runs[0]) / "report", opts)
    if json_:
        print_json(res)
        return
    for r in res["runs"]:
        gt = ""
        if res["ground_truth"]:
            p, c = r["precision"], r["coverage"]
            gt = "  skill precision (ground truth) " + ("n/a" if p is None else f"{p:.3f}")
            gt += "  coverage " + ("n/a" if c is None else f"{c:.2f}")
        out.print(
            f"{r['label']:>12}  {r['frames']:>8,} frames  {r['episodes']:>6} episodes{gt}  '{r['target']}'"
        )
    out.print(f"report: {res['html']} ({res['bytes'] / 1e6:.2f} MB, {res['seconds']:.1f} s)")


def register(app: typer.Typer) -> None:
    app.command("report")(report)
