"""The behaviour encoder of a prior (:mod:`hsr_curate.latent.behavior`), trained and cached.

Normalisation stats come from the prior, and a fitted encoder is cached under
``cache_root()/behavior/<fingerprint+config hash>`` so every method and re-run shares it.
Training streams the prior through ``iter_lowdim`` and subsamples at most ``max_train_frames``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from hsr_curate.cache import cache_root, file_fingerprint, stable_hash
from hsr_curate.config import RetrieveConfig
from hsr_curate.console import info
from hsr_curate.data import Source
from hsr_curate.errors import DataError
from hsr_curate.fsutil import atomic_cache_dir
from hsr_curate.latent.behavior import BehaviorEncoder, Latents, VAEParams, behavior_features
from hsr_curate.latent.vae import fit_with_progress
from hsr_curate.scale.engine import Engine


# ---- prior-level helpers ----------------------------------------------------------------------------
def encoder_key(src: Source, params: VAEParams) -> str:
    """Data fingerprint (files under data/ + info.json) + mapping + VAE config."""
    fp = file_fingerprint(src.root / "data")
    info_json = (src.root / "meta" / "info.json").read_text()
    return stable_hash(fp, info_json, src.keys("state"), src.keys("action"), asdict(params))


def encoder_dir(src: Source, params: VAEParams) -> Path:
    return cache_root() / "behavior" / encoder_key(src, params)


def _training_set(src: Source, params: VAEParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Streamed pass: exact mean/std over all frames plus a seeded subsample to train on."""
    rng = np.random.default_rng(params.seed)
    keep_p = min(1.0, params.max_train_frames / max(1, src.num_frames))
    s1 = s2 = None
    n = 0
    parts = []
    for b in src.iter_lowdim(("state", "action")):
        x = behavior_features(b["state"], b["action"]).astype(np.float64)
        s1 = x.sum(0) if s1 is None else s1 + x.sum(0)
        s2 = (x**2).sum(0) if s2 is None else s2 + (x**2).sum(0)
        n += len(x)
        parts.append(
            x[rng.random(len(x)) < keep_p].astype(np.float32) if keep_p < 1 else x.astype(np.float32)
        )
    if n == 0:
        raise DataError(f"{src.root}: prior has no frames")
    mean = s1 / n
    std = np.sqrt(np.maximum(s2 / n - mean**2, 0))
    return np.concatenate(parts), mean, std


def fit_encoder(src: Source, params: VAEParams) -> BehaviorEncoder:
    x, mean, std = _training_set(src, params)
    return fit_with_progress(BehaviorEncoder(params), x, stats=(mean, std))


def get_encoder(src: Source, cfg: RetrieveConfig | VAEParams, retrain: bool = False) -> BehaviorEncoder:
    """The cached encoder for this prior + config, training (and caching) it when absent."""
    params = cfg if isinstance(cfg, VAEParams) else VAEParams.from_config(cfg)
    d = encoder_dir(src, params)
    if not retrain and (d / "encoder.json").is_file() and (d / "model.safetensors").is_file():
        try:
            return BehaviorEncoder.load(d)
        except (OSError, ValueError, KeyError, RuntimeError):
            info(f"cached behaviour encoder at {d} is unreadable; retraining")
    info(f"training behaviour encoder on {src.num_frames} prior frames (cache: {d})")
    enc = fit_encoder(src, params)
    with atomic_cache_dir(d) as tmp:
        enc.save(tmp)
    return enc


def _shards(src: Source, enc: BehaviorEncoder, engine: Engine | None):
    from hsr_curate.scale.jobs import PriorShards

    return PriorShards.build(src, enc, engine)


def encode_source(
    src: Source, enc: BehaviorEncoder, episodes: list[int] | None = None, engine: Engine | None = None
) -> Latents:
    """Latents of all frames or of ``episodes`` (global order): the engine's shard jobs, unstored,
    so they are the very latents retrieval ranks (one latent path)."""
    return _shards(src, enc, engine).latents(episodes)


def score_source(
    src: Source,
    enc: BehaviorEncoder,
    z_target: np.ndarray,
    episodes: list[int] | None = None,
    engine: Engine | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(score, episode_index, frame_index) of every frame (of ``episodes``), scored shard by shard
    like rerank / BR: latents are never all in memory."""
    score, ep, fr = _shards(src, enc, engine).scores(z_target, episodes)
    return score.astype(np.float32), ep.astype(np.int32), fr.astype(np.int32)
