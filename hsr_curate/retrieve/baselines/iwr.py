"""Importance-Weighted Retrieval (IWR, Xie et al.): density ratio p_target(z) / p_prior(z) in the VAE latent.

Both densities are Gaussian KDEs with Scott's bandwidth in the latent standardised by the prior's
statistics: the target KDE over every target frame, the prior KDE over a seeded subsample of at most
``PRIOR_KDE_POINTS`` prior frames (an O(N·n) estimate instead of O(N²)). Log-densities use
log-sum-exp over BLAS distance blocks. The frames with the highest weight are kept: the top
``iwr_fraction`` (10%) of the prior's frames by default, or the frame budget of ``--budget``; the
manifest records each segment's mean ``weight`` (the importance weight, which the co-training
sampler draws by) and the mean log-weight as ``score``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from hsr_curate.config import RetrieveConfig
from hsr_curate.retrieve.base import BEHAVIOUR_FIELDS, RetrievalContext, Selection
from hsr_curate.retrieve.baselines.br import BEHAVIOUR_FEATURES
from hsr_curate.retrieve.frames import frame_rows, top_k
from hsr_curate.retrieve.hsr import budget_reads, fraction_budget

PRIOR_KDE_POINTS = 8192
BLOCK = 16384


def scott_bandwidth(n: int, d: int) -> float:
    """Scott's rule for unit-variance data: n^(-1/(d+4))."""
    return float(max(n, 2) ** (-1.0 / (d + 4)))


def kde_logpdf(x: np.ndarray, points: np.ndarray, h: float) -> np.ndarray:
    """log of an isotropic Gaussian KDE with bandwidth ``h`` over ``points``, evaluated at ``x``."""
    d = x.shape[1]
    p2 = (points.astype(np.float64) ** 2).sum(1)
    out = np.empty(len(x))
    norm = np.log(len(points)) + 0.5 * d * np.log(2 * np.pi * h * h)
    for i in range(0, len(x), BLOCK):
        xb = x[i : i + BLOCK].astype(np.float64)
        sq = np.maximum((xb**2).sum(1)[:, None] + p2[None, :] - 2 * xb @ points.T.astype(np.float64), 0)
        out[i : i + len(xb)] = logsumexp(-sq / (2 * h * h), axis=1) - norm
    return out


def log_importance_weights(z: np.ndarray, z_target: np.ndarray, z_prior_sample: np.ndarray) -> np.ndarray:
    """log p_target(z) − log p_prior(z), after standardising with the prior sample's statistics."""
    mu, sd = z_prior_sample.mean(0), np.maximum(z_prior_sample.std(0), 1e-6)
    zs, zt, zp = ((a - mu) / sd for a in (z, z_target, z_prior_sample))
    d = z.shape[1]
    return kde_logpdf(zs, zt, scott_bandwidth(len(zt), d)) - kde_logpdf(zs, zp, scott_bandwidth(len(zp), d))


class ImportanceWeightedRetrieval:
    name = "iwr"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return (*budget_reads(cfg, ("iwr_fraction",)), *BEHAVIOUR_FIELDS)  # seed: the KDE sample too

    def select(self, ctx: RetrievalContext) -> Selection:
        budget, basis = fraction_budget(ctx, ctx.cfg.iwr_fraction)
        lat = ctx.prior_latents
        rng = np.random.default_rng(ctx.cfg.seed)
        sample = lat.z[rng.choice(len(lat), size=min(PRIOR_KDE_POINTS, len(lat)), replace=False)]
        logw = log_importance_weights(lat.z, ctx.target_latents, sample)
        keep = top_k(logw, min(budget, len(lat)))
        rows = frame_rows(
            lat.episode_index[keep],
            lat.frame_index[keep],
            logw[keep],
            "iwr",
            weight=np.exp(logw[keep]),
            score_kind="log_weight",
        )
        stats = {
            "budget_frames": budget,
            "budget_basis": basis,
            "kde_prior_points": len(sample),
            "kept_min_log_weight": float(logw[keep].min()),
            "features": BEHAVIOUR_FEATURES,
        }
        return Selection(rows, stats)
