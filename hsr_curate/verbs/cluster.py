"""``hsr-curate cluster``: discover K skills from a prior's instructions (HSR §IV-A).

Default features are ``skill`` (verb phrase with objects masked + polarity); ``--features plain`` is
the paper's whole-instruction variant. K-means is unweighted by default (each distinct action text
or instruction counts once), so a skill with few episodes is not swallowed by a frequent one;
``--weight-by-episodes`` weights points by their episode count.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hsr_curate.config import ClusterConfig
from hsr_curate.console import out, print_json
from hsr_curate.verbs._config_options import ENGINE_FLAGS, TEXT_ENGINE_EXCLUDED, config_options
from hsr_curate.verbs._options import InstructionKeysOpt, JsonOpt, MappingOpt

if TYPE_CHECKING:
    from hsr_curate.skills.stage import ClusterResult


@config_options(
    ClusterConfig, flags={"embedder.model": "--model", **ENGINE_FLAGS}, exclude=TEXT_ENGINE_EXCLUDED
)
def cluster(
    prior: Annotated[str, typer.Argument(help="Prior dataset (local LeRobot root or Hub repo id).")],
    out_dir: Annotated[Path, typer.Option("--out", help="Skills dir to write (skills.json, ...).")],
    materialize: Annotated[
        Path | None, typer.Option(help="Also write a copy of the prior with a per-frame skill_index.")
    ] = None,
    plot: Annotated[bool, typer.Option(help="Write skills_map.png (PCA of instruction features).")] = False,
    config: Annotated[Path | None, typer.Option(help="run.yaml with a 'cluster' section.")] = None,
    mapping: MappingOpt = None,
    instruction_keys: InstructionKeysOpt = None,
    overwrite: Annotated[bool, typer.Option(help="Replace existing outputs.")] = False,
    json_: JsonOpt = False,
    *,
    cfg: ClusterConfig,
) -> None:
    """Embed distinct instructions, K-means them into skills, name and describe each skill.

    Every distinct instruction variant is a point (``--instruction-keys``; the droid preset reads
    the three language_instruction* columns); an episode's skill is decided by its variants.
    Episodes without an instruction are left out and counted.
    """
    from hsr_curate.data.mapping import split_keys
    from hsr_curate.skills.stage import run_cluster

    res = run_cluster(
        prior, out_dir, cfg, overwrite=overwrite, materialize=materialize, plot=plot, mapping=mapping,
        instruction_keys=split_keys(instruction_keys),
    )  # fmt: skip
    if json_:
        print_json(res)
        return
    _print_table(res)


def _print_table(summary: ClusterResult) -> None:
    from rich.table import Table

    k, n, feats = summary.k, summary.n_instructions, summary.features
    t = Table(
        "id",
        "name",
        "instr.",
        "episodes",
        "frames",
        "mean len",
        "cohesion",
        "examples",
        title=f"{k} skills from {n} instructions ({feats} features)",
    )
    for s in summary.skills:
        t.add_row(
            str(s["skill_index"]),
            s["name"],
            str(s["n_instructions"]),
            str(s["n_episodes"]),
            str(s["n_frames"]),
            f"{s['mean_length']:.1f}",
            f"{s['cohesion']:.3f}",
            "\n".join(e[:60] for e in s["examples"][:5]),
        )
    out.print(t)
    e = summary.episodes
    if e["without_instruction"]:
        out.print(
            f"left out {e['without_instruction']} of {e['episodes']} episodes without an instruction "
            f"(e.g. {e['without_instruction_examples']}); clustered {e['with_instruction']}"
        )
    tm = summary.timing_s
    out.print("time: " + ", ".join(f"{k.removesuffix('_s')} {v:.1f} s" for k, v in tm.items()))
    curve = summary.k_selection.get("curve")
    if curve:
        out.print("silhouette by K: " + ", ".join(f"{c['k']}: {c['silhouette']:.3f}" for c in curve))
    out.print(f"wrote {summary.out}" + (f" and {summary.materialized}" if summary.materialized else ""))
    if summary.plot is not None:
        out.print(f"map: {summary.plot}")


def register(app: typer.Typer) -> None:
    app.command("cluster")(cluster)
