"""HSR hybrid retrieval (paper §IV-B): language stage over plan subtasks, then behaviour rerank.

D_lang = ∪_subtasks top-M prior episodes by instruction cosine (within the subtask's skill when the
plan grounds subtasks in a skill set: PLAN.json ``skills_dir`` + ``skill_index``, whose
``episode_skills.parquet`` says which prior episodes belong to each skill — sentence embeddings
alone put "open" and "close the drawer" at cosine ~0.9); D_rerank = the top F% of D_lang's
frames by s(f) = max_j −‖z_f − z_j^target‖₂ in the behaviour VAE's latent. ``--no-decompose``
queries with the full target instruction instead of the subtasks; ``--no-rerank`` stops at D_lang.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hsr_curate.config import RetrieveConfig
from hsr_curate.errors import HsrError
from hsr_curate.retrieve.base import (
    BEHAVIOUR_FIELDS,
    LANGUAGE_FIELDS,
    SCORE_SAMPLE,
    RetrievalContext,
    Selection,
    score_sample,
)
from hsr_curate.retrieve.frames import episode_rows, frame_rows, keep_count, n_frames
from hsr_curate.retrieve.language import language_stage


def _language(ctx: RetrievalContext, queries: list[str]) -> tuple[pd.DataFrame, list[dict]]:
    """The language stage with this context's settings (top M, floor, skill gates), over the
    candidate episodes that have an instruction (failures and empty instructions never rank)."""
    if ctx.language_episodes.empty:
        keys = ", ".join(ctx.prior.labels.instruction_keys)
        raise HsrError(
            f"{ctx.prior.root}/meta/episodes: no candidate episode has an instruction (an empty task "
            f"string in every one, field 'tasks'; instruction keys: {keys}); pass "
            "--instruction-keys, or use a method that does not read language (br, iwr, strap, random, all)"
        )
    return language_stage(
        ctx.language_episodes,
        queries,
        ctx.cfg.top_episodes,
        ctx.embedder,
        ctx.cfg.min_similarity,
        gates=ctx.gates(queries),
    )


def language_rows(ctx: RetrievalContext, queries: list[str]) -> tuple[pd.DataFrame, dict]:
    """Retrieval set ``lang`` rows (whole episodes) and the per-query facts for ``retrieval.json``."""
    lang, per_query = _language(ctx, queries)
    if lang.empty:
        raise HsrError(
            "--plan: no subtask (nor the instruction) matches any prior episode; nothing to retrieve"
        )
    rows = episode_rows(
        lang, "lang", subtask=lang["subtask"].to_numpy(), score=lang["score"].to_numpy(), score_kind="cosine"
    )
    rows["subtasks"] = lang["subtasks"].to_numpy()
    features = f"instruction embeddings ({ctx.embedder.name}) of the prior's episodes"
    return rows, {"queries": queries, "per_query": per_query, "features": features}


def rerank_rows(ctx: RetrievalContext, lang: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """Top F% of ``lang``'s frames by behaviour similarity to the target demos, as segments, and
    the top-k result itself (its score sample feeds ``behavior_scores.parquet``).

    Scored shard by shard (per-shard top-k, then an exact merge), so memory stays bounded and
    ``--engine ray`` spreads the VAE encoding over workers with an identical result.
    """
    k = keep_count(ctx.cfg.keep_frames, n_frames(lang))
    top = ctx.behavior_top_k(k, lang["episode_index"].tolist(), sample=SCORE_SAMPLE)
    sub_of = pd.Series(lang["subtask"].to_numpy(), index=lang["episode_index"].to_numpy())
    ep = top["episode_index"]
    rows = frame_rows(
        ep, top["frame_index"], top["score"], "rerank", subtask=sub_of.loc[ep].to_numpy(), score_kind="neg_l2"
    )
    return rows, top


class HSR:
    """The paper's method. Decomposes via the plan; two stages unless ``--no-rerank``."""

    name = "hsr"
    decomposes = True
    ranks_language = True

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        gate = ("skill_gate",) if cfg.decompose else ()
        rerank = ("keep_frames", *BEHAVIOUR_FIELDS) if cfg.rerank else ()
        return ("decompose", *gate, *LANGUAGE_FIELDS, "rerank", *rerank)

    def select(self, ctx: RetrievalContext) -> Selection:
        lang, stats = language_rows(ctx, ctx.queries())
        parts, scores = [lang], None
        if ctx.cfg.rerank:
            rerank, top = rerank_rows(ctx, lang)
            parts.append(rerank)
            scores, stats["behavior_scores"] = score_sample(top)
            stats["features"] += "; rerank: behaviour VAE latent of (state, action)"
        stats.update(decompose=ctx.cfg.decompose, rerank=ctx.cfg.rerank)
        return Selection(pd.concat(parts, ignore_index=True), stats, scores)


def budget_reads(cfg: RetrieveConfig, paper_rule: tuple[str, ...]) -> tuple[str, ...]:
    """The fields :func:`baseline_budget` reads under ``cfg``, plus ``paper_rule`` (the method's
    own selection setting) when the paper's rule applies."""
    if cfg.budget_frames:
        return ("budget", "budget_frames")
    if cfg.budget == "paper":
        return ("budget", *paper_rule)
    gate = ("skill_gate",) if cfg.decompose else ()
    return ("budget", "decompose", *gate, *LANGUAGE_FIELDS, "keep_frames")


def baseline_budget(ctx: RetrievalContext) -> tuple[int | None, str]:
    """The frame budget of a frame-level baseline (br, iwr, strap, flow) and where it comes from.

    ``(None, "paper")``: the method's own published selection rule. Otherwise a frame count:
    ``budget_frames`` when set, else from HSR's language stage on the same target and plan (cheap):
    ``rerank`` = |D_rerank| = round(F × |D_lang| frames), ``matched`` = |D_lang| + |D_rerank|, the
    frames HSR trains on in total (D_lang to pretrain, D_rerank to finetune).
    """
    cfg = ctx.cfg
    if cfg.budget_frames:
        return int(cfg.budget_frames), "budget_frames"
    if cfg.budget == "paper":
        return None, "paper"
    queries = ctx.subtasks if ctx.subtasks and cfg.decompose else [ctx.demos.task]
    # a prior without any instruction still has a budget: frame-level methods do not read language
    lang, _ = _language(ctx, queries) if len(ctx.language_episodes) else (pd.DataFrame(), None)
    if lang.empty:
        lang_frames = int(round(np.mean(ctx.prior_episodes["length"]) * len(queries)))
    else:
        lang_frames = n_frames(episode_rows(lang, "lang"))
    rerank = keep_count(cfg.keep_frames, lang_frames)
    if cfg.budget == "rerank":
        return rerank, "hsr_rerank"
    return min(lang_frames + rerank, ctx.prior.num_frames), "hsr_matched"


def fraction_budget(ctx: RetrievalContext, fraction: float) -> tuple[int, str]:
    """The method's budget, or ``fraction`` of the prior's frames under the paper's rule."""
    n, basis = baseline_budget(ctx)
    if n is None:
        n = max(1, int(round(fraction * ctx.prior.num_frames)))
    return min(n, ctx.prior.num_frames), basis
