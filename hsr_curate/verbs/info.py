"""``hsr-curate info``: what a LeRobot dataset holds, without decoding a frame."""

from __future__ import annotations

from typing import Annotated

import typer

from hsr_curate.console import out, print_json


def info(
    dataset: Annotated[str, typer.Argument(help="Local dataset root or Hub repo id.")],
    revision: Annotated[str | None, typer.Option(help="Hub revision (branch, tag or commit).")] = None,
    mapping: Annotated[str | None, typer.Option(help="Feature mapping preset or YAML file.")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Print episodes, frames, fps, features, distinct tasks, robot type and codebase version."""
    from rich.table import Table

    from hsr_curate.data import open_dataset

    src = open_dataset(dataset, revision=revision, mapping=mapping)
    d = src.describe()
    eps = src.episodes
    d["episode_length"] = {
        "min": int(eps["length"].min()),
        "mean": float(eps["length"].mean()),
        "max": int(eps["length"].max()),
    }
    d["task_list"] = src.tasks[:50]
    if json_:
        print_json(d)
        return
    out.print(f"[bold]{d['repo_id']}[/bold]  ({d['root']})")
    out.print(
        f"codebase {d['codebase_version']} · robot {d['robot_type']} · {d['fps']} fps · "
        f"{d['episodes']} episodes · {d['frames']} frames · {d['tasks']} tasks · "
        f"episode length {d['episode_length']['min']}–{d['episode_length']['max']} "
        f"(mean {d['episode_length']['mean']:.1f})"
    )
    t = Table("feature", "dtype", "shape", title="features")
    for k, ft in d["features"].items():
        t.add_row(k, str(ft["dtype"]), str(tuple(ft["shape"])))
    out.print(t)
    tasks = src.tasks
    out.print(f"tasks ({len(tasks)}): " + "; ".join(tasks[:8]) + (" …" if len(tasks) > 8 else ""))


def register(app: typer.Typer) -> None:
    app.command("info")(info)
