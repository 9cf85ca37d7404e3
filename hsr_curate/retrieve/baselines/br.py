"""Behavior Retrieval (Du et al. 2023): keep the prior frames closest to the target in the VAE latent.

The same score as HSR's rerank, s(f) = max_j −‖z_f − z_j^target‖₂, but over *every* prior frame
(no language stage). Selection, as published: min-max normalise s over the prior and keep every
frame with a normalised similarity ≥ δ (``br_threshold``, 0.75 as in the authors' low-dim runs;
the paper then trains on them with binary weights). With a frame budget (``--budget rerank|matched``
or ``budget_frames``) it keeps the top-N frames by s instead. Both are exact sharded passes.
"""

from __future__ import annotations

from hsr_curate.config import RetrieveConfig
from hsr_curate.retrieve.base import (
    BEHAVIOUR_FIELDS,
    SCORE_SAMPLE,
    RetrievalContext,
    Selection,
    score_sample,
)
from hsr_curate.retrieve.frames import frame_rows
from hsr_curate.retrieve.hsr import baseline_budget, budget_reads

BEHAVIOUR_FEATURES = "behaviour VAE latent of (state, action)"


class BehaviorRetrieval:
    name = "br"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return (*budget_reads(cfg, ("br_threshold",)), *BEHAVIOUR_FIELDS)

    def select(self, ctx: RetrievalContext) -> Selection:
        budget, basis = baseline_budget(ctx)
        stats = {"budget_basis": basis, "features": BEHAVIOUR_FEATURES}
        if budget is None:
            zt, delta = ctx.target_latents, ctx.cfg.br_threshold
            top, cutoff = ctx.prior_shards.above(zt, delta, ctx.pool_episodes, SCORE_SAMPLE)
            stats.update(threshold=ctx.cfg.br_threshold, score_cutoff=cutoff)
        else:  # sharded, streamed, exact
            top = ctx.behavior_top_k(min(budget, ctx.prior.num_frames), sample=SCORE_SAMPLE)
        stats["budget_frames"] = int(len(top["index"]))
        rows = frame_rows(top["episode_index"], top["frame_index"], top["score"], "br", score_kind="neg_l2")
        scores, stats["behavior_scores"] = score_sample(top)
        return Selection(rows, stats, scores)
