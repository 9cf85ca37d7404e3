"""Behavior Retrieval (Du et al. 2023): keep the prior frames closest to the target in the VAE latent.

The same score as HSR's rerank, s(f) = max_j −‖z_f − z_j^target‖₂, but over *every* prior frame
(no language stage). Budget: HSR's frame count on the same target (``budget_frames`` overrides),
so retrieved sizes are comparable.
"""

from __future__ import annotations

from hsr_curate.retrieve.base import RetrievalContext, Selection
from hsr_curate.retrieve.behavior import nearest_target_score, score_source
from hsr_curate.retrieve.frames import frame_rows, top_k
from hsr_curate.retrieve.hsr import hsr_frame_budget


class BehaviorRetrieval:
    name = "br"
    decomposes = False
    two_stage = False

    def select(self, ctx: RetrievalContext) -> Selection:
        budget, basis = hsr_frame_budget(ctx)
        if "prior_latents" in ctx.__dict__:  # another method already encoded the prior
            lat = ctx.prior_latents
            scores, ep, fr = (
                nearest_target_score(lat.z, ctx.target_latents),
                lat.episode_index,
                lat.frame_index,
            )
        else:  # streamed: only scores stay in memory
            scores, ep, fr = score_source(ctx.prior, ctx.encoder, ctx.target_latents)
        keep = top_k(scores, min(budget, len(scores)))
        rows = frame_rows(ep[keep], fr[keep], scores[keep], "lang")
        return Selection(rows, {"budget_frames": budget, "budget_basis": basis})
