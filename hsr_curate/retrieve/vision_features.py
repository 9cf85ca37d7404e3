"""A prior's frame latents (flow or appearance) and the target's, computed through the shard engine.

The frame VAE is fitted once per prior + camera + feature settings and cached under
``cache_root()/vision/<key>``, like the behaviour encoder. Its training sample is a seeded share
of every shard's frames (at most ``vision.max_train_frames``), featurised by engine jobs; when the
sample is the whole prior, those features are encoded on the spot and written to the latent store,
so no frame is decoded twice. Prior latents then live in the same content-keyed shard store as
behaviour latents (``--features`` or a default directory), and the target's come from the same job.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hsr_curate.cache import cache_root, file_fingerprint, stable_hash
from hsr_curate.config import RetrieveConfig
from hsr_curate.console import info
from hsr_curate.data import Source
from hsr_curate.errors import DataError
from hsr_curate.fsutil import atomic_cache_dir
from hsr_curate.latent.vae import fit_with_progress
from hsr_curate.latent.vision import FrameFeatures, ImageEncoder, ImageVAEParams
from hsr_curate.scale.cameras import CameraSpec, camera_spec
from hsr_curate.scale.engine import LocalEngine
from hsr_curate.scale.image_jobs import FrameFeatureJob, FrameLatentJob
from hsr_curate.scale.jobs import PriorShards
from hsr_curate.scale.shards import SHARD_FRAMES, plan_shards, source_urls
from hsr_curate.scale.store import ShardStore, latents_table

DESCRIBE = {
    "flow": "optical flow ({method}, OpenCV, classical: replaces FlowRetrieval's learned GMFlow) "
    "from frame t to t+{horizon} of `{camera}` at {size} px, embedded by a flow VAE ({latent}-d) "
    "trained on the prior",
    "image": "`{camera}` frames at {grid} px embedded by an image VAE ({latent}-d) trained on the "
    "prior (replaces STRAP's DINOv2, which cannot load offline)",
}


@dataclass
class VisionFeatures:
    """Everything a frame-level method needs: prior shards over the frame latents, target latents."""

    kind: str
    camera: CameraSpec
    feats: FrameFeatures
    encoder: ImageEncoder
    prior_shards: PriorShards
    target_z: np.ndarray  # aligned with the RetrievalContext's demo frames

    def describe(self) -> str:
        p, f = self.encoder.params, self.feats
        return DESCRIBE[self.kind].format(
            method=f.method.upper() if f.method == "dis" else "Farnebäck",
            horizon=f.horizon,
            camera=self.camera.key,
            size=f.frame_size,
            grid=f.grid,
            latent=p.latent,
        )


def encoder_dir(src: Source, camera: CameraSpec, feats: FrameFeatures, params: ImageVAEParams) -> Path:
    fp = file_fingerprint(src.root / "data")
    key = stable_hash(
        fp, (src.root / "meta" / "info.json").read_text(), camera.identity(), asdict(feats), asdict(params)
    )
    return cache_root() / "vision" / key


def _fit(
    src: Source,
    camera: CameraSpec,
    feats: FrameFeatures,
    params: ImageVAEParams,
    cfg: RetrieveConfig,
    engine,
    store,
):
    """Train the frame VAE on a seeded sample of the prior's frames (all of them when few)."""
    e = cfg.engine
    shards = plan_shards(source_urls(src, e.remote_base), e.shard_frames or SHARD_FRAMES)
    keep = min(1.0, params.max_train_frames / max(1, src.num_frames))
    parts = engine.map(
        FrameFeatureJob(camera, feats, keep, params.seed), shards, desc=f"{feats.kind} features"
    )
    x = np.concatenate([p[3] for p in parts]) if parts else np.zeros((0, feats.dim), np.float32)
    enc = fit_with_progress(ImageEncoder(params), x)
    if keep >= 1 and store is not None:  # every frame featurised already: encode and store it now
        job = FrameLatentJob(enc.to_bytes(), camera, feats, str(store))
        st = ShardStore(store)
        for shard, (idx, ep, fr, xs) in zip(shards, parts, strict=True):
            if not st.has(job.key(shard)):
                st.write(job.key(shard), latents_table(idx, ep, fr, enc.transform(xs)))
    return enc


def get_image_encoder(src: Source, camera, feats, params, cfg, engine, store) -> ImageEncoder:
    """The cached frame VAE for this prior + camera + features + config, trained when absent."""
    d = encoder_dir(src, camera, feats, params)
    if (d / "encoder.json").is_file() and (d / "model.safetensors").is_file():
        try:
            return ImageEncoder.load(d)
        except (OSError, ValueError, KeyError, RuntimeError):
            info(f"cached frame encoder at {d} is unreadable; retraining")
    info(f"training the {feats.kind} VAE on {src.root} ({camera.key}; cache: {d})")
    enc = _fit(src, camera, feats, params, cfg, engine, store)
    with atomic_cache_dir(d) as tmp:
        enc.save(tmp)
    return enc


def _default_store(src: Source, camera: CameraSpec, feats: FrameFeatures, params: ImageVAEParams) -> Path:
    return (
        cache_root()
        / "features"
        / stable_hash(str(src.root.resolve()), camera.identity(), asdict(feats), asdict(params), length=16)
    )


def _target_latents(
    target: Source, demos, camera: CameraSpec, feats: FrameFeatures, enc: ImageEncoder
) -> np.ndarray:
    """The demo frames' latents, in the order of ``demos`` (episode_index, frame_index).

    The whole target is encoded once into its own store, so every task of a multi-task target
    (``--all-tasks``) reads it from there.
    """
    store = (
        cache_root()
        / "features"
        / stable_hash("target", str(target.root.resolve()), enc.to_bytes(), length=16)
    )
    job = FrameLatentJob(enc.to_bytes(), camera, feats, str(store))
    lat = PriorShards.over(target, job, LocalEngine()).latents()
    pos = {
        (int(e), int(f)): i for i, (e, f) in enumerate(zip(lat.episode_index, lat.frame_index, strict=True))
    }
    try:
        rows = [pos[(int(e), int(f))] for e, f in zip(demos.episode_index, demos.frame_index, strict=True)]
    except KeyError as err:
        raise DataError(f"{target.root}/data: demo frame {err.args[0]} has no camera frame") from err
    return lat.z[np.asarray(rows, np.int64)]


def vision_features(ctx, kind: str) -> VisionFeatures:
    """Frame latents of ``kind`` ("flow" | "image") for a retrieval context's prior and target."""
    cfg = ctx.cfg
    e = cfg.engine
    camera = camera_spec(ctx.prior, cfg.vision.camera, e.remote_base)
    t_camera = camera_spec(ctx.target, cfg.vision.camera or camera.key)
    feats = FrameFeatures.from_config(kind, cfg.vision, ctx.prior.fps)
    params = ImageVAEParams.from_config(feats, cfg)
    store = e.features or _default_store(ctx.prior, camera, feats, params)
    enc = get_image_encoder(ctx.prior, camera, feats, params, cfg, ctx.engine, store)
    job = FrameLatentJob(enc.to_bytes(), camera, feats, str(store))
    shards = PriorShards.over(ctx.prior, job, ctx.engine, e.shard_frames, e.remote_base)
    target_z = _target_latents(ctx.target, ctx.demos, t_camera, feats, enc)
    return VisionFeatures(kind, camera, feats, enc, shards, target_z)
