"""Flow Retrieval (Lin et al. 2024), offline: retrieve prior frames whose motion looks like the target's.

FR embeds the optical flow between a frame and a future frame (o_t → o_{t+8}) with a VAE trained on
the prior's flow, scores every prior frame by s(f) = max_j −‖z_f − z_j^target‖₂ in that latent
and keeps the top δ share of the prior (``flow_fraction``, 10%: its retrieval script's default
threshold). Here the flow is OpenCV's classical DIS (or Farnebäck) flow instead of GMFlow, which
needs pretrained weights; the flow VAE is a small CNN on a pooled flow grid instead of ResNet-18,
and its latents are cached per shard like the behaviour latents (:mod:`hsr_curate.latent.vision`).
FR's flow-prediction auxiliary loss belongs to its policy, not its retrieval, and is not used.
"""

from __future__ import annotations

from hsr_curate.config import RetrieveConfig
from hsr_curate.retrieve.base import VISION_FIELDS, RetrievalContext, Selection
from hsr_curate.retrieve.frames import frame_rows
from hsr_curate.retrieve.hsr import budget_reads, fraction_budget


class FlowRetrieval:
    name = "flow"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return (*budget_reads(cfg, ("flow_fraction",)), *VISION_FIELDS)

    def select(self, ctx: RetrievalContext) -> Selection:
        v = ctx.vision("flow")
        budget, basis = fraction_budget(ctx, ctx.cfg.flow_fraction)
        top = v.prior_shards.top_k(v.target_z, budget, ctx.pool_episodes)
        rows = frame_rows(top["episode_index"], top["frame_index"], top["score"], "flow", score_kind="neg_l2")
        stats = {
            "budget_frames": budget,
            "budget_basis": basis,
            "fraction": ctx.cfg.flow_fraction if basis == "paper" else None,
            "features": v.describe(),
        }
        return Selection(rows, stats)
