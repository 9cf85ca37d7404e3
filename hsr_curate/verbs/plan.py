"""``hsr-curate plan``: decompose a target instruction into scored candidate plans (HSR §IV-A).

The default planner is ``rules`` (offline, deterministic); ``openai`` talks to any OpenAI-compatible
endpoint (``--base-url``, ``--model``, key from the env var named by config ``api_key_env``);
``local`` runs a transformers model dir or a .gguf file.

Every run checks the chosen plan (:mod:`hsr_curate.plan.check`) and records what it flags in
PLAN.json ``warnings``; ``--check`` makes a flagged plan exit 1 (a CI gate), and without ``--out``
only checks, writing nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import PlanConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import config_options
from hsr_curate.verbs._options import JsonOpt


@config_options(PlanConfig, exclude={"embedder": "plan embeds with the embedder the skills were made with"})
def plan(
    instruction: Annotated[str, typer.Argument(help="The target task instruction.")],
    out_file: Annotated[
        Path | None, typer.Option("--out", help="PLAN.json to write (optional with --check).")
    ] = None,
    skills: Annotated[Path | None, typer.Option(help="Skills dir from `hsr-curate cluster`.")] = None,
    human_plan: Annotated[
        Path | None, typer.Option(help="JSON/YAML list of subtasks to use instead.")
    ] = None,
    check: Annotated[
        bool, typer.Option("--check", help="Exit 1 when the plan check flags anything.")
    ] = False,
    config: Annotated[Path | None, typer.Option(help="run.yaml with a 'plan' section.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing PLAN.json.")] = False,
    json_: JsonOpt = False,
    *,
    cfg: PlanConfig,
) -> None:
    """Propose candidate plans, map subtasks to skills, score them and write PLAN.json."""
    from hsr_curate.errors import CheckFailed, HsrError
    from hsr_curate.plan.stage import run_plan

    if out_file is None and not check:
        raise HsrError("plan: --out PLAN.json is required (or pass --check to only check the plan)")
    res = run_plan(instruction, cfg, skills, human_plan, out_file, overwrite=overwrite)
    doc = res.document()
    if json_:  # the PLAN.json document itself (tests/plan: --json == PLAN.json), without ``out``
        print_json(doc)
    else:
        _print(doc, out_file)
    if check and doc["warnings"]:
        raise CheckFailed(f"plan check: {len(doc['warnings'])} problem(s) flagged (listed above)")


def _print(doc: dict, path: Path | None) -> None:
    from rich.table import Table

    names = {}
    if doc.get("skills_dir"):
        from hsr_curate.skills.skillset import SkillSet

        names = dict(enumerate(SkillSet.load(doc["skills_dir"]).names))
    t = Table(
        "#",
        "score",
        "S_sem",
        "subtasks → skill (similarity, C)",
        title=f"{doc['planner']} plans for: {doc['instruction']} (mode {doc['mode']})",
    )
    from hsr_curate.plan.check import flagged_subtasks

    flagged = flagged_subtasks(doc.get("warnings", []))
    for i, p in enumerate(doc["candidates"]):
        lines = []
        for j, st in enumerate(p["subtasks"], start=1):
            sk = st["skill_index"]
            tail = "" if sk is None else f"  → {names.get(sk, sk)} ({st['skill_similarity']:.2f}"
            tail += (
                ""
                if sk is None
                else (f", C={st['confidence']:.2f})" if st["confidence"] is not None else ")")
            )
            mark = "[yellow]⚠[/yellow] " if i == 0 and j in flagged else ""
            lines.append(f"{mark}{st['instruction']}{tail}")
        t.add_row(
            ("*" if i == 0 else "") + str(i),
            f"{p['score']:.3f}",
            f"{p['semantic_score']:.3f}",
            "\n".join(lines),
        )
    out.print(t)
    if doc["unscored_skills"]:
        out.print("[yellow]skills are unscored: C = 1 for every skill[/yellow]")
    for r in doc.get("rejected", []):
        out.print(f"rejected plan {r['index']}: {r['reason']}")
    for w in doc.get("warnings", []):
        out.print(f"[yellow]⚠ {w}[/yellow]")
    if not doc.get("warnings"):
        out.print("plan check: nothing flagged")
    if path is not None:
        out.print(f"wrote {path}")


def register(app: typer.Typer) -> None:
    app.command("plan")(plan)
