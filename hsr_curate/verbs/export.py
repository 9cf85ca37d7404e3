"""``hsr-curate export``: hand a retrieval output to external trainers (LeRobot datasets or a manifest)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from hsr_curate.console import out, print_json
from hsr_curate.verbs._options import JsonOpt


def export(
    out_dir: Annotated[
        Path, typer.Argument(help="A retrieve OUT_DIR (d_lang/, d_rerank/, manifest.parquet).")
    ],
    format: Annotated[
        Literal["lerobot", "manifest"], typer.Option("--format", help="lerobot | manifest")
    ] = "lerobot",
    dest: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Copy/write here (lerobot: default in place; manifest: OUT_DIR/export_manifest)."
        ),
    ] = None,
    stage: Annotated[
        str | None, typer.Option("--stage", help="manifest: lang | rerank | all (default: the final stage).")
    ] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace --out if it exists.")] = False,
    json_: JsonOpt = False,
) -> None:
    """Verify the subsets load with lerobot and print how to train, or write source frame ranges + weights."""
    from hsr_curate.export.handoff import export_lerobot, export_manifest

    if format == "lerobot":
        res = export_lerobot(out_dir, dest, overwrite=overwrite)
    else:
        res = export_manifest(out_dir, dest, stage=stage, overwrite=overwrite)
    if json_:
        print_json(res)
        return
    if format == "lerobot":
        for stage_name, s in res["subsets"].items():
            out.print(
                f"[bold]{stage_name}[/bold] {s['root']}: loads with LeRobotDataset "
                f"({s['episodes']} episodes, {s['frames']} frames, {s['fps']} fps)"
            )
            out.print(f"  train: {s['train']}", markup=False)
            if "sample_weights" in s:
                out.print(f"  per-frame weights: {s['sample_weights_usage']}", markup=False)
        return
    idx = "global from_index/to_index included" if res["global_index"] else "episode-local ranges only"
    out.print(f"{res['rows']} ranges, {res['frames']} frames (stage {res['stage']}, {idx}) → {res['out']}")
    for f in res["files"]:
        if f.endswith("sample_weights.parquet"):
            out.print(f"per-frame weights (index, weight against the source): {f}", markup=False)


def register(app: typer.Typer) -> None:
    app.command("export")(export)
