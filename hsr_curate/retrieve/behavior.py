"""Behaviour encoder: a state-action VAE trained on the prior, as in Behavior Retrieval (Du et al. 2023).

Why a VAE: rerank, BR and IWR compare *what the robot does* rather than what the instruction says,
and a small latent trained on the prior puts similar (state, action) pairs close in L2 while keeping
distances meaningful across the prior (the KL term keeps the latent dense and unit-scaled). The
encoder is sklearn-shaped (``fit`` / ``transform``, state set by ``fit``, deterministic per seed),
normalisation stats come from the prior, and a fitted encoder is cached under
``cache_root()/behavior/<fingerprint+config hash>`` so every method and re-run shares it.
Training streams the prior through ``iter_lowdim`` and subsamples at most ``max_train_frames``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hsr_curate.cache import cache_root, file_fingerprint, stable_hash
from hsr_curate.config import RetrieveConfig
from hsr_curate.console import info, progress
from hsr_curate.data import Source
from hsr_curate.errors import ConfigError, DataError
from hsr_curate.fsutil import atomic_dir

ENCODE_BATCH = 65536
#: blocks smaller than this are zero-padded: BLAS takes another code path for very few rows (GEMV),
#: whose float results differ in the last bits, and a frame's latent must not depend on its batch
MIN_BLOCK = 64


@dataclass(frozen=True)
class VAEParams:
    """Hyper-parameters of the behaviour VAE (the defaults live in ``RetrieveConfig``)."""

    latent: int = 16
    kl_weight: float = 1e-3
    epochs: int = 20
    hidden: int = 256
    batch_size: int = 512
    lr: float = 1e-3
    max_train_frames: int = 500_000
    seed: int = 0

    @classmethod
    def from_config(cls, cfg: RetrieveConfig) -> VAEParams:
        if cfg.vae_use_images:
            raise ConfigError("retrieve.vae_use_images: image features are not implemented; use state-action")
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


def _build(d_in: int, p: VAEParams):
    import torch
    from torch import nn

    class VAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            h = p.hidden
            self.enc = nn.Sequential(
                nn.Linear(d_in, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 2 * p.latent)
            )
            self.dec = nn.Sequential(
                nn.Linear(p.latent, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, d_in)
            )

        def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            mu, logvar = self.enc(x).chunk(2, dim=-1)
            return mu, logvar.clamp(-10, 10)

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            mu, logvar = self.encode(x)
            z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
            return self.dec(z), mu, logvar

    return VAE()


class BehaviorEncoder:
    """``fit(X)`` on prior features, ``transform(X) -> float32 [n, latent]`` (the posterior mean)."""

    def __init__(self, params: VAEParams | None = None) -> None:
        self.params = params or VAEParams()
        self.mean_: np.ndarray | None = None
        self.std_: np.ndarray | None = None
        self.model_ = None
        self.history_: list[float] = []

    # -- fit ------------------------------------------------------------------------------------
    def set_stats(self, mean: np.ndarray, std: np.ndarray) -> BehaviorEncoder:
        self.mean_ = np.asarray(mean, np.float32)
        self.std_ = np.maximum(np.asarray(std, np.float32), 1e-6)  # constant dims stay finite
        return self

    def fit(self, x: np.ndarray) -> BehaviorEncoder:
        import torch

        p = self.params
        x = np.asarray(x, np.float32)
        if len(x) == 0:
            raise DataError("behaviour encoder: no frames to train on")
        if self.mean_ is None:
            self.set_stats(x.mean(0), x.std(0))
        torch.manual_seed(p.seed)
        gen = torch.Generator().manual_seed(p.seed)
        model = _build(x.shape[1], p)
        opt = torch.optim.Adam(model.parameters(), lr=p.lr)
        data = torch.from_numpy(self._norm(x))
        bs = min(p.batch_size, len(data))
        with progress() as bar:
            task = bar.add_task("train behaviour VAE", total=p.epochs, status="")
            for _ in range(p.epochs):
                perm = torch.randperm(len(data), generator=gen)
                total = 0.0
                for i in range(0, len(data) - bs + 1, bs):
                    xb = data[perm[i : i + bs]]
                    recon, mu, logvar = model(xb)
                    rec = ((recon - xb) ** 2).sum(-1).mean()
                    kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()
                    loss = rec + p.kl_weight * kl
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    total += float(loss.detach()) * len(xb)
                self.history_.append(total / max(1, (len(data) // bs) * bs))
                bar.update(task, advance=1, status=f"loss {self.history_[-1]:.3f}")
        self.model_ = model.eval()
        return self

    # -- transform ------------------------------------------------------------------------------
    def _norm(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, np.float32) - self.mean_) / self.std_).astype(np.float32)

    def transform(self, x: np.ndarray) -> np.ndarray:
        import torch

        if self.model_ is None:
            raise RuntimeError("BehaviorEncoder.transform before fit/load")
        out = []
        with torch.inference_mode():
            for i in range(0, len(x), ENCODE_BATCH):
                xb = self._norm(x[i : i + ENCODE_BATCH])
                n = len(xb)
                if n < MIN_BLOCK:
                    xb = np.concatenate([xb, np.zeros((MIN_BLOCK - n, xb.shape[1]), np.float32)])
                mu, _ = self.model_.encode(torch.from_numpy(xb))
                out.append(mu.numpy()[:n])
        return (
            np.concatenate(out).astype(np.float32) if out else np.zeros((0, self.params.latent), np.float32)
        )

    # -- persistence ----------------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        from safetensors.torch import save_file

        directory = Path(directory)
        save_file(self.model_.state_dict(), str(directory / "model.safetensors"))
        meta = {**self._meta(), "history": self.history_}
        (directory / "encoder.json").write_text(json.dumps(meta, indent=1))

    def to_bytes(self) -> bytes:
        """The fitted encoder as one self-contained blob (how it travels to remote workers).

        Weights and stats only (no loss history), so the blob — and every shard key derived from
        it — is the same whether the encoder was just trained or loaded from the cache.
        """
        from safetensors.torch import save

        weights = save({k: v.contiguous() for k, v in self.model_.state_dict().items()})
        return json.dumps(self._meta()).encode() + b"\n" + weights

    @classmethod
    def from_bytes(cls, blob: bytes) -> BehaviorEncoder:
        from safetensors.torch import load

        head, weights = blob.split(b"\n", 1)
        return cls._from_parts(json.loads(head), load(weights))

    @classmethod
    def load(cls, directory: Path) -> BehaviorEncoder:
        from safetensors.torch import load_file

        directory = Path(directory)
        meta = json.loads((directory / "encoder.json").read_text())
        enc = cls._from_parts(meta, load_file(str(directory / "model.safetensors")))
        enc.history_ = list(meta.get("history", []))
        return enc

    def _meta(self) -> dict:
        return {
            "params": asdict(self.params),
            "mean": self.mean_.tolist(),
            "std": self.std_.tolist(),
            "d_in": len(self.mean_),
        }

    @classmethod
    def _from_parts(cls, meta: dict, state_dict: dict) -> BehaviorEncoder:
        enc = cls(VAEParams(**meta["params"])).set_stats(np.array(meta["mean"]), np.array(meta["std"]))
        model = _build(int(meta["d_in"]), enc.params)
        model.load_state_dict(state_dict)
        enc.model_ = model.eval()
        return enc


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
    return BehaviorEncoder(params).set_stats(mean, std).fit(x)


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
    with atomic_dir(d, overwrite=True) as tmp:
        enc.save(tmp)
    return enc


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


def iter_latents(src: Source, enc: BehaviorEncoder, episodes: list[int] | None = None) -> Iterator[Latents]:
    """Latents batch by batch: all frames streamed via ``iter_lowdim``, or ``episodes`` read columnar."""
    if episodes is not None:
        batches = iter([src.read_lowdim(("state", "action"), episodes=list(episodes))])
    else:
        batches = src.iter_lowdim(("state", "action"), batch_frames=ENCODE_BATCH)
    for b in batches:
        z = enc.transform(behavior_features(b["state"], b["action"]))
        yield Latents(z, b["episode_index"].astype(np.int64), b["frame_index"].astype(np.int64))


def encode_source(src: Source, enc: BehaviorEncoder, episodes: list[int] | None = None) -> Latents:
    """Latents of all frames or of ``episodes``, concatenated."""
    parts = list(iter_latents(src, enc, episodes))
    if not parts:
        return Latents(
            np.zeros((0, enc.params.latent), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64)
        )
    return Latents(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in ("z", "episode_index", "frame_index"))
    )


def score_source(
    src: Source, enc: BehaviorEncoder, z_target: np.ndarray, episodes: list[int] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(score, episode_index, frame_index) of every frame, streamed: latents are never all in memory."""
    sc, ep, fr = [], [], []
    for lat in iter_latents(src, enc, episodes):
        sc.append(nearest_target_score(lat.z, z_target).astype(np.float32))
        ep.append(lat.episode_index.astype(np.int32))
        fr.append(lat.frame_index.astype(np.int32))
    if not sc:
        return np.zeros(0, np.float32), np.zeros(0, np.int32), np.zeros(0, np.int32)
    return np.concatenate(sc), np.concatenate(ep), np.concatenate(fr)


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
