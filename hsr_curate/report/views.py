"""Plain dicts the page template renders, computed from the artifacts (no I/O beyond them).

Kept apart from the template so every number on the page is computed — and testable — here, and
the template only lays them out.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from hsr_curate.report.artifacts import Run

TOP_TASKS = 5  # prior tasks (one strip each) per subtask, and per method without subtasks
NO_HISTOGRAM = {"histogram": None, "sampled": None, "sample_of": None, "keep_label": None}


def _num(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(f) else f


def plan_view(plan: dict, skill_names: list[str] | None, colors: list[str] | None) -> dict:
    """The chosen plan and every candidate with S_sem, Π C(s), Score; the rejected with reasons."""

    def subtask(s: dict) -> dict:
        k = s.get("skill_index")
        k = int(k) if isinstance(k, int | float) and k == k else None
        known = k is not None and skill_names is not None and 0 <= k < len(skill_names)
        return {
            "instruction": str(s.get("instruction", "")),
            "skill_index": k,
            "skill_name": skill_names[k] if known else None,
            "color": colors[k] if known and colors else "#8a8f98",
            "similarity": _num(s.get("skill_similarity")),
            "confidence": _num(s.get("confidence")),
        }

    def candidate(c: dict, i: int) -> dict:
        subs = [subtask(s) for s in c.get("subtasks") or [] if isinstance(s, dict)]
        confs = [s["confidence"] for s in subs]
        prod = float(np.prod([c_ for c_ in confs if c_ is not None])) if any(confs) else None
        return {
            "rank": i + 1,
            "subtasks": subs,
            "semantic_score": _num(c.get("semantic_score")),
            "confidence_product": prod,
            "score": _num(c.get("score")),
        }

    chosen = plan.get("chosen") or {}
    cands = [candidate(c, i) for i, c in enumerate(plan.get("candidates") or []) if isinstance(c, dict)]
    chosen_v = candidate(chosen, 0)
    key = [s["instruction"] for s in chosen_v["subtasks"]]
    for c in cands:
        c["chosen"] = [s["instruction"] for s in c["subtasks"]] == key
    rejected = [
        {
            "index": r.get("index"),
            "reason": str(r.get("reason", "")),
            "raw": str(r.get("raw") or "")[:240],
        }
        for r in plan.get("rejected") or []
        if isinstance(r, dict)
    ]
    return {
        "instruction": str(plan.get("instruction", "")),
        "chosen": chosen_v,
        "candidates": cands,
        "rejected": rejected,
        "planner": plan.get("planner"),
        "model": plan.get("model"),
        "mode": plan.get("mode"),
        "unscored": bool(plan.get("unscored_skills")),
    }


def skills_table(skills: list[dict], colors: list[str], used: set[int]) -> list[dict]:
    """Skill name, sizes, C(s) and its parts L̃ (normalised held-out loss) and H̃ (horizon)."""
    rows = []
    for i, s in enumerate(skills):
        c = s.get("confidence") if isinstance(s.get("confidence"), dict) else {}
        rows.append(
            {
                "index": i,
                "name": str(s.get("name", i)),
                "color": colors[i],
                "instructions": int(s.get("n_instructions") or len(s.get("instructions") or [])),
                "episodes": int(s.get("n_episodes") or 0),
                "frames": int(s.get("n_frames") or 0),
                "C": _num(c.get("C")),
                "L_norm": _num(c.get("L_norm")),
                "H_norm": _num(c.get("H_norm")),
                "L_val": _num(c.get("L_val")),
                "H": _num(c.get("H")),
                "examples": [str(x) for x in (s.get("examples") or [])[:3]],
                "used": i in used,
            }
        )
    return rows


def segments_by_episode(rows: pd.DataFrame) -> dict[int, list[tuple[int, int]]]:
    out: dict[int, list[tuple[int, int]]] = {}
    for e, a, b in rows[["episode_index", "from_frame", "to_frame"]].itertuples(index=False):
        out.setdefault(int(e), []).append((int(a), int(b)))
    return {e: sorted(v) for e, v in out.items()}


def _in_query(rows: pd.DataFrame, q: int) -> pd.Series:
    """Rows a query retrieved: its own (``subtask_index``) or shared (``subtasks`` lists it)."""
    own = rows["subtask_index"] == q if "subtask_index" in rows else pd.Series(False, index=rows.index)
    if "subtasks" in rows:
        shared = rows["subtasks"].fillna("").astype(str).map(lambda s: str(q) in s.split(","))
        return own | shared
    return own


def task_groups(
    rows: pd.DataFrame, kept: dict[int, list[tuple[int, int]]], lengths: pd.Series, by_score: bool
) -> list[dict]:
    """The prior tasks of ``rows`` (best first: by language score, or by frames kept), each with
    the episode that keeps the most frames as its representative (one strip per task: five
    episodes of one task would show one thing five times)."""
    if rows.empty:
        return []
    per_ep = rows.groupby("episode_index", sort=True).agg(task=("task", "first"), score=("score", "max"))
    per_ep["kept"] = [sum(b - a for a, b in kept.get(int(e), [])) for e in per_ep.index]
    per_ep["length"] = [int(lengths.get(int(e), 0)) for e in per_ep.index]
    groups = []
    for task, g in per_ep.groupby("task", sort=False):
        rep = g.sort_values(["kept", "score"], ascending=False, kind="stable").index[0]
        length = int(g.at[rep, "length"]) or max((b for _, b in kept.get(int(rep), [])), default=1)
        groups.append(
            {
                "task": str(task),
                "score": _num(g["score"].max()) if by_score else None,  # cosine of the language stage
                "episodes": len(g),
                "kept": int(g["kept"].sum()),
                "frames": int(g["length"].sum()),
                "episode": {
                    "episode_index": int(rep),
                    "length": length,
                    "segments": kept.get(int(rep), []),
                    "kept": int(g.at[rep, "kept"]),
                    "strip": None,  # a thumbs.Strip once decoded
                },
            }
        )
    key = (
        (lambda t: (-(t["score"] or 0), -t["kept"])) if by_score else (lambda t: (-t["kept"], -t["episodes"]))
    )
    return sorted(groups, key=key)[:TOP_TASKS]


def query_views(run: Run, lengths: pd.Series, plan_subtasks: list[dict]) -> list[dict]:
    """Per query (plan subtask, or the full instruction): similarity, top prior tasks, kept ranges."""
    if not run.queries:
        return []
    lang = run.rows(run.first_stage)  # the language set (hsr), or the one set of a baseline
    rerank = run.rows("rerank") if "rerank" in run.summary.get("stages", {}) else None
    kept = segments_by_episode(run.rows())  # what the final dataset holds of each episode
    facts = {int(p.get("subtask", i)): p for i, p in enumerate(run.per_query)}
    by_text = {str(s.get("instruction")): s for s in plan_subtasks}
    out = []
    for q, text in enumerate(run.queries):
        mine = lang[_in_query(lang, q)]
        f = facts.get(q, {})
        in_rerank = rerank[_in_query(rerank, q)] if rerank is not None else None
        out.append(
            {
                "index": q,
                "instruction": text,
                "plan": by_text.get(text),
                "best_similarity": _num(f.get("best_similarity")),
                "best_retrieved": _num(f.get("best_retrieved")),  # None in a retrieval.json before it
                "skill_gated": f.get("skill_gated"),
                "lang_episodes": int(mine["episode_index"].nunique()),
                "lang_frames": int((mine["to_frame"] - mine["from_frame"]).sum()),
                "rerank_frames": None
                if in_rerank is None
                else int((in_rerank["to_frame"] - in_rerank["from_frame"]).sum()),
                "episode_ids": [int(e) for e in mine["episode_index"]],
                "tasks": task_groups(mine, kept, lengths, by_score=True),
                **NO_HISTOGRAM,  # filled from behavior_scores.parquet when the method scored
            }
        )
    return out


def retrieved_view(run: Run, lengths: pd.Series) -> dict:
    """For methods without queries: the prior tasks contributing most frames, with their ranges."""
    rows = run.rows()
    return {"tasks": task_groups(rows, segments_by_episode(rows), lengths, by_score=False), **NO_HISTOGRAM}


def run_summary(run: Run, label: str, color: str) -> dict:
    """One row of the methods table."""
    rows = run.rows()
    frames = int((rows["to_frame"] - rows["from_frame"]).sum())
    prior_frames = int((run.summary.get("prior") or {}).get("frames") or 0)
    per_task = (
        (rows["to_frame"] - rows["from_frame"]).groupby(rows["task"]).sum().sort_values(ascending=False)
    )
    stages = {}
    for name, st in (run.summary.get("stages") or {}).items():
        stages[name] = {
            "frames": int(st.get("frames", 0)),
            "episodes": int(st.get("episodes", 0)),
            "fraction": _num(st.get("prior_fraction")),
        }
    return {
        "label": label,
        "method": run.method,
        "color": color,
        "dir": str(run.dir),
        "final_stage": run.final_stage,
        "frames": frames,
        "episodes": int(rows["episode_index"].nunique()),
        "segments": len(rows),
        "fraction": frames / prior_frames if prior_frames else None,
        "tasks": int(len(per_task)),
        "top_task": str(per_task.index[0]) if len(per_task) else "",
        "top_share": float(per_task.iloc[0] / frames) if frames else None,
        "stages": stages,
        "parameters": run.parameters,
    }


def task_share_table(runs: list[Run], labels: list[str]) -> pd.DataFrame:
    """Prior task × run label: share of that run's final-stage frames."""
    cols = {}
    for run, label in zip(runs, labels, strict=True):
        rows = run.rows()
        fr = (rows["to_frame"] - rows["from_frame"]).groupby(rows["task"]).sum()
        cols[label] = fr / max(1, int(fr.sum()))
    return pd.DataFrame(cols).fillna(0.0)


def overlap_table(runs: list[Run], labels: list[str]) -> list[dict]:
    """Shared frames between every pair of runs (as a share of the smaller), for a small matrix."""
    sets = []
    for run in runs:
        rows = run.rows()
        idx = [
            e * 1_000_000_000 + np.arange(a, b)
            for e, a, b in rows[["episode_index", "from_frame", "to_frame"]].itertuples(index=False)
        ]
        sets.append(np.unique(np.concatenate(idx)) if idx else np.zeros(0, np.int64))
    out = []
    for i, a in enumerate(sets):
        row = {"label": labels[i], "cells": []}
        for j, b in enumerate(sets):
            n = len(np.intersect1d(a, b, assume_unique=True))
            row["cells"].append(n / max(1, min(len(a), len(b))) if i != j else None)
        out.append(row)
    return out
