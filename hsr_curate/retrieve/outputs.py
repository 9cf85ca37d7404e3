"""The artifact set every method writes: subsets, manifest, ``retrieval.json``, dataset cards.

Identical for HSR and the baselines, so results differ only in what was selected. Subsets are new
LeRobot v3 datasets written by :mod:`hsr_curate.data.writer` (whole episodes via
``write_episodes``, frame ranges via ``write_segments``); ``--no-copy`` writes the manifest and
summary only, for priors too large to copy.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import pandas as pd

from hsr_curate import __version__
from hsr_curate.cache import dataset_files_key
from hsr_curate.console import dumps
from hsr_curate.data import Segment
from hsr_curate.data.manifest import subset_dir
from hsr_curate.export.weights import WEIGHTS_FILE, subset_weights, weighted, write_weights
from hsr_curate.retrieve.base import SCORES_FILE, RetrievalContext, Selection
from hsr_curate.retrieve.frames import n_frames

CARDS_DIR = Path(__file__).resolve().parent.parent / "cards"


def task_histogram(rows: pd.DataFrame) -> list[dict]:
    """Frames per prior task, largest first (the card's and the report's histogram)."""
    if rows.empty:
        return []
    frames = (rows["to_frame"] - rows["from_frame"]).groupby(rows["task"]).sum().sort_values(ascending=False)
    total = int(frames.sum())
    return [{"task": t, "frames": int(f), "share": float(f) / total} for t, f in frames.items()]


def set_counts(rows: pd.DataFrame, prior_frames: int) -> dict:
    """A retrieval set's size; ``median_segment_frames`` says how fragmented it is (a frame-level cut
    makes many short segments, which a chunked policy sees mostly as padding: train warns)."""
    f = n_frames(rows)
    lengths = rows["to_frame"] - rows["from_frame"]
    return {
        "segments": len(rows),
        "episodes": int(rows["episode_index"].nunique()),
        "frames": f,
        "median_segment_frames": float(lengths.median()) if len(rows) else 0.0,
        "prior_fraction": f / max(1, prior_frames),
    }


def per_subtask_counts(rows: pd.DataFrame, queries: list[str]) -> list[dict]:
    """Frames and rows attributed to each query (best-match attribution)."""
    out = []
    lengths = rows["to_frame"] - rows["from_frame"]
    for q, text in enumerate(queries):
        mask = rows["subtask_index"] == q
        out.append(
            {"subtask": q, "instruction": text, "rows": int(mask.sum()), "frames": int(lengths[mask].sum())}
        )
    return out


def label_counts(rows: pd.DataFrame, pool: pd.DataFrame) -> dict:
    """Selected episodes without an instruction, and failed ones (only with --include-failures)."""
    eps = pool.set_index("episode_index").loc[rows["episode_index"].unique()]
    return {
        "without_instruction": int((eps["variants"].map(len) == 0).sum()),
        "failed": int((~eps["success"].astype(bool)).sum()),
    }


def pool_line(c: dict) -> str:
    """One line on what the candidate pool left out (the CLI summary)."""
    parts = [f"candidate pool: {c['pool_episodes']} of {c['episodes']} prior episodes"]
    if c.get("success_key"):
        kept = "kept (--include-failures)" if c["include_failures"] else "left out"
        parts.append(f"{c['failed']} failed ({c['success_key']}) {kept}")
    else:
        parts.append("no success flag (every episode counts as successful)")
    parts.append(f"{c['without_instruction']} without an instruction (not ranked by language)")
    return "; ".join(parts)


def summary(ctx: RetrievalContext, method, sel: Selection, rows: pd.DataFrame, parameters: dict) -> dict:
    prior_frames = int(ctx.prior.episodes["length"].sum())
    queries = sel.stats.get("queries", [])
    sets = {}  # retrieval.json "stages": one entry per retrieval set (manifest column ``stage``)
    for name in sel.retrieval_sets:
        r = rows[rows["stage"] == name]
        sets[name] = {
            **set_counts(r, prior_frames),
            **label_counts(r, ctx.prior_episodes),
            "dir": subset_dir(name),
            "per_subtask": per_subtask_counts(r, queries) if queries else [],
            "histogram": task_histogram(r),
        }
    return {
        "schema_version": 1,
        "method": method.name,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "version": __version__,
        # roots resolved, like the plan's path: train (a --no-copy retrieval), export and report
        # read them from wherever they run, not from retrieve's working directory
        "prior": {
            "root": _abs(ctx.prior.root),
            "files": dataset_files_key(ctx.prior.root),  # train on a --no-copy retrieval checks it
            "repo_id": ctx.prior.repo_id,
            "revision": ctx.prior.revision,
            "episodes": ctx.prior.num_episodes,
            "frames": prior_frames,
            "fps": ctx.prior.fps,
            "mapping": ctx.prior.mapping.name,
        },
        "candidates": ctx.pool.counts,
        "target": {
            "root": _abs(ctx.target.root),
            "repo_id": ctx.target.repo_id,
            "task": ctx.demos.task,
            "episodes": ctx.demos.episodes,
            "frames": len(ctx.demos.state),
        },
        "plan": {
            "path": str(ctx.plan.get("_path")) if ctx.plan else None,
            "subtasks": ctx.subtasks if method.decomposes else [],
            "used": bool(method.decomposes and ctx.cfg.decompose and ctx.subtasks),
            "skills_dir": _abs(ctx.plan.get("_skills_dir")) if ctx.plan else None,  # the gate's skills
        },
        "parameters": parameters,
        "stages": sets,
        "final_stage": sel.retrieval_sets[-1] if sel.retrieval_sets else None,
        "method_stats": {k: v for k, v in sel.stats.items() if k != "queries"},
        "queries": queries,
    }


def _abs(path) -> str | None:
    return str(Path(path).resolve()) if path is not None else None


def _render_card(summ: dict, retrieval_set: str, method_doc: str) -> str:
    """The subset's README.md. Cards get published, so local paths appear by name only
    (``retrieval.json`` keeps the full paths for this machine)."""
    from jinja2 import Environment, FileSystemLoader, StrictUndefined

    from hsr_curate.console import card_value

    env = Environment(
        loader=FileSystemLoader(CARDS_DIR), undefined=StrictUndefined, keep_trailing_newline=True
    )
    st = summ["stages"][retrieval_set]
    per_query = summ["method_stats"].get("per_query", [])
    return env.get_template("subset.md.j2").render(
        license="other",
        title=f'{summ["method"]} retrieval ({st["dir"]}) for "{summ["target"]["task"]}"',
        description=f"Retrieved from `{summ['prior']['repo_id']}` for target `{summ['target']['repo_id']}`.",
        method=summ["method"],
        method_doc=method_doc,
        features=summ["method_stats"].get("features") or "—",
        stage=retrieval_set,
        prior={**summ["prior"], "root": Path(summ["prior"]["root"]).name},
        target=summ["target"],
        plan={
            **summ["plan"],
            "path": Path(summ["plan"]["path"]).name if summ["plan"]["path"] else None,
            "per_query": per_query if summ["plan"]["used"] else [],
        },
        candidates=summ["candidates"],
        reads_language=bool(per_query),
        parameters={k: card_value(v) for k, v in summ["parameters"].items()},
        counts=st,
        histogram=st["histogram"],
        created=summ["created"],
        version=summ["version"],
    )


def write_outputs(
    ctx: RetrievalContext,
    method,
    sel: Selection,
    rows: pd.DataFrame,
    out: Path,
    parameters: dict,
    no_copy: bool,
) -> dict:
    """Write everything for one target task into ``out`` (an existing, empty directory)."""
    summ = summary(ctx, method, sel, rows, parameters)
    summ["plan"]["path"] = (
        str(ctx.plan["_path"]) if ctx.plan and "_path" in ctx.plan else summ["plan"]["path"]
    )
    doc = (type(method).__doc__ or "").strip().splitlines()
    method_doc = doc[0] if doc else ""
    if not no_copy:
        from hsr_curate.data.writer import write_episodes, write_segments

        for name in sel.retrieval_sets:
            r = rows[rows["stage"] == name]
            dest = out / summ["stages"][name]["dir"]
            repo_id = f"{ctx.prior.repo_id.split('/')[-1]}_{method.name}_{dest.name}"
            lengths = ctx.prior_episodes.set_index("episode_index")["length"]
            whole = (r["from_frame"] == 0).all() and (
                r["to_frame"].to_numpy() == lengths.loc[r["episode_index"]].to_numpy()
            ).all()
            if whole and r["episode_index"].is_unique:
                write_episodes(
                    ctx.prior, sorted(int(e) for e in r["episode_index"]), dest, repo_id=f"local/{repo_id}"
                )
            else:
                segs = [
                    Segment(int(a), int(b), int(c))
                    for a, b, c in r[["episode_index", "from_frame", "to_frame"]].itertuples(index=False)
                ]
                write_segments(ctx.prior, sorted(segs), dest, repo_id=f"local/{repo_id}")
            if weighted(r):  # e.g. IWR: the weights as lerobot's static sample weighter reads them
                write_weights(dest / WEIGHTS_FILE, subset_weights(r, dest))
            (dest / "README.md").write_text(_render_card(summ, name, method_doc))
    else:
        for name in sel.retrieval_sets:
            (out / f"README.{summ['stages'][name]['dir']}.md").write_text(
                _render_card(summ, name, method_doc)
            )
    _write_manifest(out, rows, summ)
    if sel.scores is not None:
        sel.scores.to_parquet(out / SCORES_FILE, index=False)
    (out / "retrieval.json").write_text(dumps(summ))
    return summ


def _write_manifest(out: Path, rows: pd.DataFrame, summ: dict) -> None:
    from hsr_curate.data.manifest import write_manifest

    write_manifest(
        out, rows, {k: summ[k] for k in ("method", "prior", "target", "parameters", "final_stage")}
    )
