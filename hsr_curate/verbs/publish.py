"""``hsr-curate publish``: push a retrieved subset to the Hugging Face Hub with a provenance card."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import PublishConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import config_options
from hsr_curate.verbs._options import JsonOpt


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return str(n)


@config_options(PublishConfig)
def publish(
    subset: Annotated[Path, typer.Argument(help="A retrieved subset, e.g. OUT_DIR/d_rerank.")],
    repo_id: Annotated[str, typer.Option("--repo-id", help="Hub dataset repo, 'user/name'.")],
    cfg: PublishConfig,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print what would be uploaded; contact nothing.")
    ] = False,
    config: Annotated[Path | None, typer.Option("--config", help="run.yaml (section 'publish').")] = None,
    json_: JsonOpt = False,
) -> None:
    """Upload SUBSET (a LeRobot dataset from `retrieve`) with a card carrying the retrieval's provenance.

    The token comes from HF_TOKEN or `hf auth login`; it is never printed or uploaded.
    """
    from hsr_curate.publish.hub import publish as run

    res = run(subset, repo_id, cfg, dry_run=dry_run)
    if json_:
        print_json(res)
        return
    if dry_run:
        rev = f" (branch {cfg.branch})" if cfg.branch else ""
        out.print(
            f"[bold]dry run[/bold]: would upload to dataset '{repo_id}'{rev}, tags {', '.join(res['tags'])}"
        )
        for f in res["files"]:
            out.print(f"  {_size(f['size']):>10}  {f['path']}")
        out.print(f"  {_size(res['total_bytes']):>10}  total ({len(res['files'])} files)")
        out.print("--- README.md ---")
        out.print(res["card"], markup=False)
        return
    out.print(f"published {res['files']} files ({_size(res['total_bytes'])}) to {res['url']}")
    out.print(f"commit {res['commit']}, tags {', '.join(res['tags'])}")
    out.print(f'load: LeRobotDataset("{repo_id}")')


def register(app: typer.Typer) -> None:
    app.command("publish")(publish)
