"""The behaviour encoder: a state-action VAE (Behavior Retrieval, Du et al. 2023) and its latents.

Why a VAE: rerank, BR and IWR compare *what the robot does* rather than what the instruction says,
and a small latent trained on the prior puts similar (state, action) pairs close in L2 while keeping
distances meaningful across the prior (the KL term keeps the latent dense and unit-scaled). The
encoder is sklearn-shaped (``fit`` / ``transform``, state set by ``fit``, deterministic per seed).
Training it on a prior and caching it is :mod:`hsr_curate.retrieve.behavior`'s job; the shard jobs
of :mod:`hsr_curate.scale.jobs` only run a fitted one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsr_curate.config import RetrieveConfig, config_default
from hsr_curate.errors import ConfigError, DataError
from hsr_curate.latent.vae import LatentVAE, vae_module


@dataclass(frozen=True)
class VAEParams:
    """Hyper-parameters of the behaviour VAE (the defaults live in ``RetrieveConfig``)."""

    latent: int = config_default(RetrieveConfig, "vae_latent")
    kl_weight: float = config_default(RetrieveConfig, "vae_kl_weight")
    epochs: int = config_default(RetrieveConfig, "vae_epochs")
    hidden: int = config_default(RetrieveConfig, "vae_hidden")
    batch_size: int = config_default(RetrieveConfig, "vae_batch_size")
    lr: float = config_default(RetrieveConfig, "vae_lr")
    max_train_frames: int = config_default(RetrieveConfig, "vae_max_train_frames")
    seed: int = config_default(RetrieveConfig, "seed")

    @classmethod
    def from_config(cls, cfg: RetrieveConfig) -> VAEParams:
        if cfg.vae_use_images:
            raise ConfigError(
                "retrieve.vae_use_images: the behaviour VAE reads state-action; image features are "
                "--method flow or --strap-features images"
            )
        return cls(
            latent=cfg.vae_latent,
            kl_weight=cfg.vae_kl_weight,
            epochs=cfg.vae_epochs,
            hidden=cfg.vae_hidden,
            batch_size=cfg.vae_batch_size,
            lr=cfg.vae_lr,
            max_train_frames=cfg.vae_max_train_frames,
            seed=cfg.seed,
        )


def behavior_features(state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The VAE's input: state and action side by side, float32."""
    return np.concatenate([np.asarray(state, np.float32), np.asarray(action, np.float32)], axis=1)


def _mlp_vae(d_in: int, p: VAEParams):
    from torch import nn

    h = p.hidden
    enc = nn.Sequential(nn.Linear(d_in, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 2 * p.latent))
    dec = nn.Sequential(nn.Linear(p.latent, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, d_in))
    return vae_module(enc, dec)


class BehaviorEncoder(LatentVAE):
    """The state-action VAE: an MLP encoder/decoder over normalised (state, action)."""

    params_cls = VAEParams
    label = "behaviour VAE"

    def network(self, d_in: int):
        return _mlp_vae(d_in, self.params)


@dataclass
class Latents:
    """Latent per frame, aligned with (episode_index, frame_index)."""

    z: np.ndarray
    episode_index: np.ndarray
    frame_index: np.ndarray

    def take(self, mask: np.ndarray) -> Latents:
        return Latents(self.z[mask], self.episode_index[mask], self.frame_index[mask])

    def __len__(self) -> int:
        return len(self.z)


def nearest_target_score(z: np.ndarray, z_target: np.ndarray) -> np.ndarray:
    """s(f) = max_j −‖z_f − z_j‖₂ over target frames: exact faiss ``IndexFlatL2`` search with k=1."""
    import faiss

    if len(z_target) == 0:
        raise DataError("target has no frames to compare against")
    index = faiss.IndexFlatL2(z_target.shape[1])
    index.add(np.ascontiguousarray(z_target, dtype=np.float32))
    out = np.empty(len(z), np.float64)
    for i in range(0, len(z), 1 << 18):  # bounded memory for the distance buffers
        d, _ = index.search(np.ascontiguousarray(z[i : i + (1 << 18)], dtype=np.float32), 1)
        out[i : i + len(d)] = -np.sqrt(np.maximum(d[:, 0], 0))
    return out
