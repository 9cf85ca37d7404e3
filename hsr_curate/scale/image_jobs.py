"""Shard jobs over camera frames: frame features (to train a frame VAE) and stored frame latents.

The image counterpart of :class:`~hsr_curate.scale.jobs.LatentJob`: a worker reads its shard's
rows, decodes one camera (:mod:`hsr_curate.scale.cameras`), turns frames into features
(optical flow or appearance, :class:`~hsr_curate.latent.vision.FrameFeatures`) and encodes them
with the frame VAE. Latents go to the same content-keyed :class:`~hsr_curate.scale.store.ShardStore`
(the key covers the shard's data, the camera's video files, the features and the encoder), so a
re-run or another method reuses them, and both engines give identical results.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from hsr_curate.cache import stable_hash
from hsr_curate.scale.cameras import CameraSpec, read_frames
from hsr_curate.scale.jobs import StoredLatents
from hsr_curate.scale.shards import FrameShard


@lru_cache(maxsize=4)
def _image_encoder(blob: bytes):
    from hsr_curate.latent.vision import ImageEncoder

    return ImageEncoder.from_bytes(blob)


def _shard_frames(camera: CameraSpec, feats, shard: FrameShard):
    """Ids and frames of the shard's rows, plus look-ahead rows; and how many rows are the shard's."""
    idx, ep, fr, frames = read_frames(camera, shard, feats.frame_size, feats.lookahead)
    return idx, ep, fr, frames, min(shard.rows, len(idx))


@dataclass(frozen=True)
class FrameFeatureJob:
    """Features of a seeded share ``keep`` of a shard's frames (the frame VAE's training sample)."""

    camera: CameraSpec
    feats: object  # FrameFeatures
    keep: float = 1.0
    seed: int = 0

    def __call__(self, shard: FrameShard) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        idx, ep, fr, frames, n = _shard_frames(self.camera, self.feats, shard)
        rows = np.arange(n)
        if self.keep < 1:
            rng = np.random.default_rng(int(stable_hash(self.seed, shard.key("sample"), length=8), 16))
            rows = rows[rng.random(n) < self.keep]
        return idx[rows], ep[rows], fr[rows], self.feats(ep, frames, rows)


@dataclass(frozen=True)
class FrameLatentJob(StoredLatents):
    """Frame-VAE latents of every frame of a shard (one camera, flow or appearance features)."""

    encoder: bytes
    camera: CameraSpec
    feats: object  # FrameFeatures
    store: str | None = None

    @property
    def job_key(self) -> str:
        return stable_hash("frame-latents/v1", self.encoder, self.camera.identity(), asdict(self.feats))

    @property
    def latent_dim(self) -> int:
        return _image_encoder(self.encoder).params.latent

    def encode(self, shard: FrameShard) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        idx, ep, fr, frames, n = _shard_frames(self.camera, self.feats, shard)
        x = self.feats(ep, frames, np.arange(n))
        return idx[:n], ep[:n], fr[:n], _image_encoder(self.encoder).transform(x)
