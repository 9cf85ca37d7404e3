"""``hsr-curate score``: per-skill confidence C(s) from held-out BC loss and horizon (HSR §IV-A).

Trains the bundled policy on a skill-stratified train split of the prior (cached: a re-run with the
same data and training settings reuses it, so changing ``--alpha``/``--beta`` is cheap), then writes
a new skills dir (``--out``; default ``SKILLS-scored`` beside SKILLS, atomically): a copy of SKILLS
with ``confidence`` filled in ``skills.json``, plus ``score.json`` with the split, the
per-trajectory losses and the input skills' content hash. SKILLS itself is never modified. A skill
with one episode gets no validation episode: its L_val is imputed as the largest measured one and
flagged ``imputed``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hsr_curate.config import ScoreConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import ENGINE_FLAGS, TEXT_ENGINE_EXCLUDED, config_options
from hsr_curate.verbs._options import JsonOpt, MappingOpt, SuccessKeyOpt


@config_options(ScoreConfig, flags=ENGINE_FLAGS, exclude=TEXT_ENGINE_EXCLUDED)
def score(
    prior: Annotated[str, typer.Argument(help="Prior dataset the skills were clustered from.")],
    skills: Annotated[
        Path, typer.Option("--skills", help="Skills dir from `hsr-curate cluster` (read only).")
    ],
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="Scored skills dir to write (default: SKILLS-scored beside SKILLS)."),
    ] = None,
    config: Annotated[Path | None, typer.Option(help="run.yaml with a 'score' section.")] = None,
    mapping: MappingOpt = None,
    success_key: SuccessKeyOpt = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out.")] = False,
    json_: JsonOpt = False,
    *,
    cfg: ScoreConfig,
) -> None:
    """Score every skill and write a scored copy of the skills dir (skills.json with C(s), score.json)."""
    from hsr_curate.skills.confidence import run_score

    report = run_score(
        prior, skills, cfg, out=out_dir, overwrite=overwrite, show_progress=not json_, mapping=mapping,
        success_key=success_key,
    )  # fmt: skip
    if json_:
        print_json(report)
        return
    from rich.table import Table

    t = Table("id", "name", "n_val", "L_val", "H", "L~", "H~", "C", title="skill confidence")
    for s in report.skills:
        flag = " (imputed)" if s["imputed"] else ""
        t.add_row(
            str(s["skill_index"]), s["name"], str(s["n_val"]), f"{s['L_val']:.4f}{flag}", f"{s['H']:.1f}",
            f"{s['L_norm']:.3f}", f"{s['H_norm']:.3f}", f"{s['C']:.3f}",
        )  # fmt: skip
    out.print(t)
    reused = " (reused cached finetune)" if report.reused_finetune else ""
    out.print(f"{report.n_train} train / {report.n_val} val episodes{reused}; wrote {report.out}")
    e = report.episodes
    left = [f"{e['without_skill']} without an instruction"]
    if e["success_key"]:
        left.append(f"{e['failed_excluded']} failed ({e['success_key']})")
    out.print(f"left out of scoring: {', '.join(left)} (of {e['episodes']} prior episodes)")


def register(app: typer.Typer) -> None:
    app.command("score")(score)
