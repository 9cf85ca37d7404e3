"""Frame encoders for the image-based baselines: optical flow (Flow Retrieval) and appearance (STRAP).

Both turn one camera's frames into a small per-frame vector and embed it with a CNN VAE trained on
the prior (:class:`ImageEncoder`, the :class:`~hsr_curate.latent.vae.LatentVAE` core with a conv
network), so retrieval compares frames in a learned latent like BR does in its state-action one.

- ``flow``: dense optical flow from frame t to frame t+h of the same episode (h = the flow horizon;
  the last frames of an episode pair with its final frame), computed with OpenCV's classical DIS
  (ultrafast preset, finest pyramid level at half resolution) or Farnebäck flow on ``frame_size``
  grey frames, in image-size units, area-pooled to a ``grid × grid`` map: [2, g, g]. FlowRetrieval
  uses GMFlow (learned) at 128 px; OpenCV's needs no weights and runs offline.
- ``image``: the RGB frame at the ``g × g`` grid in [0, 1]: [3, g, g]. STRAP uses DINOv2; no vision
  foundation model loads offline here, so an image VAE trained on the prior stands in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsr_curate.config import RetrieveConfig, VisionConfig, config_default
from hsr_curate.errors import ConfigError
from hsr_curate.latent.vae import LatentVAE, vae_module

KINDS = ("flow", "image")
CHANNELS = {"flow": 2, "image": 3}


@dataclass(frozen=True)
class FrameFeatures:
    """How frames become encoder inputs (part of every cache key of the features)."""

    kind: str
    frame_size: int = config_default(VisionConfig, "frame_size")
    grid: int = config_default(VisionConfig, "grid")
    horizon: int = 8  # frames (flow only; from_config derives it from flow_horizon_s and the fps)
    method: str = config_default(VisionConfig, "flow_method")  # flow only

    @property
    def dim(self) -> int:
        return CHANNELS[self.kind] * self.grid * self.grid

    @property
    def lookahead(self) -> int:
        return self.horizon if self.kind == "flow" else 0

    @classmethod
    def from_config(cls, kind: str, v: VisionConfig, fps: int) -> FrameFeatures:
        if kind not in KINDS:
            raise ConfigError(f"frame features: unknown kind '{kind}' (choose from {', '.join(KINDS)})")
        if v.grid > v.frame_size:
            raise ConfigError(f"retrieve.vision.grid: {v.grid} is larger than frame_size {v.frame_size}")
        flow = kind == "flow"
        horizon = max(1, int(round(v.flow_horizon_s * fps))) if flow else 0
        return cls(kind, v.frame_size, v.grid, horizon, v.flow_method if flow else "")

    def __call__(self, ep: np.ndarray, frames: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Inputs [len(rows), dim] float32 for ``rows`` (rows after them may serve as look-ahead)."""
        if self.kind == "flow":
            return flow_features(ep, frames, rows, self.horizon, self.method, self.grid)
        return image_features(frames[rows], self.grid)


def future_rows(ep: np.ndarray, rows: np.ndarray, horizon: int) -> np.ndarray:
    """Row of frame t + horizon in the same episode for each of ``rows`` (clamped to its last row).

    Rows are frames in order (a LeRobot data file is sorted by global index).
    """
    ep = np.asarray(ep)
    ends = np.r_[np.flatnonzero(ep[1:] != ep[:-1]), len(ep) - 1]
    last = ends[np.searchsorted(ends, rows)]
    return np.minimum(np.asarray(rows) + horizon, last)


def dis_flow():
    """OpenCV's DIS flow, ultrafast preset with its finest level at half resolution: on 32-128 px
    frames the preset's quarter resolution misses a moving object, and half is also faster there."""
    import cv2

    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    dis.setFinestScale(1)
    return dis


def flow_features(
    ep: np.ndarray,
    frames: np.ndarray,
    rows: np.ndarray,
    horizon: int,
    method: str = config_default(VisionConfig, "flow_method"),
    grid: int = config_default(VisionConfig, "grid"),
) -> np.ndarray:
    """Pooled dense flow [len(rows), 2·g·g] from frame t to t+horizon (zero at an episode's end)."""
    import cv2

    size, g = frames.shape[1], grid
    rows = np.asarray(rows, np.int64)
    out = np.zeros((len(rows), 2, g, g), np.float32)
    gray: dict[int, np.ndarray] = {}

    def grey(i: int) -> np.ndarray:
        if i not in gray:
            gray[i] = cv2.cvtColor(frames[i], cv2.COLOR_RGB2GRAY)
        return gray[i]

    dis = dis_flow() if method == "dis" else None
    for k, (i, j) in enumerate(zip(rows, future_rows(ep, rows, horizon), strict=True)):
        if j == i:
            continue
        if dis is not None:
            flow = dis.calc(grey(int(i)), grey(int(j)), None)
        else:
            flow = cv2.calcOpticalFlowFarneback(grey(int(i)), grey(int(j)), None, 0.5, 2, 7, 2, 5, 1.1, 0)
        out[k] = (cv2.resize(flow, (g, g), interpolation=cv2.INTER_AREA) / size).transpose(2, 0, 1)
    return out.reshape(len(rows), -1)


def image_features(frames: np.ndarray, grid: int) -> np.ndarray:
    """RGB frames at ``grid × grid`` in [0, 1], channels first, flattened: [n, 3·g·g]."""
    import cv2

    if len(frames) == 0:
        return np.zeros((0, 3 * grid * grid), np.float32)
    small = np.stack([cv2.resize(f, (grid, grid), interpolation=cv2.INTER_AREA) for f in frames])
    return (small.astype(np.float32) / 255.0).transpose(0, 3, 1, 2).reshape(len(frames), -1)


# ---- the encoder ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImageVAEParams:
    """Hyper-parameters of a frame VAE (defaults in :class:`~hsr_curate.config.VisionConfig`)."""

    channels: int = 2
    grid: int = config_default(VisionConfig, "grid")  # a multiple of 4
    latent: int = config_default(VisionConfig, "latent")
    kl_weight: float = config_default(VisionConfig, "kl_weight")
    epochs: int = config_default(VisionConfig, "epochs")
    batch_size: int = config_default(VisionConfig, "batch_size")
    lr: float = config_default(VisionConfig, "lr")
    max_train_frames: int = config_default(VisionConfig, "max_train_frames")
    seed: int = config_default(RetrieveConfig, "seed")

    @classmethod
    def from_config(cls, feats: FrameFeatures, cfg: RetrieveConfig) -> ImageVAEParams:
        v = cfg.vision
        return cls(
            channels=CHANNELS[feats.kind],
            grid=feats.grid,
            latent=v.latent,
            kl_weight=v.kl_weight,
            epochs=v.epochs,
            batch_size=v.batch_size,
            lr=v.lr,
            max_train_frames=v.max_train_frames,
            seed=cfg.seed,
        )


def _conv_vae(p: ImageVAEParams):
    """Encoder: two stride-2 convs and a linear head (the grid must be a multiple of 4). Decoder: a
    small MLP back to the map — transposed convs cost ~2x the training time on a CPU for the same
    latent, and only the encoder's posterior mean is ever used."""
    from torch import nn

    g4 = p.grid // 4
    enc = nn.Sequential(
        nn.Unflatten(1, (p.channels, p.grid, p.grid)),
        nn.Conv2d(p.channels, 16, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Conv2d(16, 32, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Flatten(),
        nn.Linear(32 * g4 * g4, 2 * p.latent),
    )
    dec = nn.Sequential(nn.Linear(p.latent, 256), nn.ReLU(), nn.Linear(256, p.channels * p.grid * p.grid))
    return vae_module(enc, dec)


class ImageEncoder(LatentVAE):
    """A conv VAE over [channels, grid, grid] frame features (flow or RGB)."""

    params_cls = ImageVAEParams
    label = "frame VAE"

    def stats(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One mean / std per channel, shared by its pixels: a pixel that rarely moves (or changes)
        must not be blown up by its own near-zero std, as per-dimension scaling would do."""
        p = self.params
        per = np.asarray(x, np.float64).reshape(len(x), p.channels, -1)
        mean, std = per.mean((0, 2)), per.std((0, 2))
        return np.repeat(mean, p.grid * p.grid), np.repeat(std, p.grid * p.grid)

    def network(self, d_in: int):
        p = self.params
        if d_in != p.channels * p.grid * p.grid:
            raise ConfigError(f"frame VAE: input has {d_in} values, expected {p.channels}x{p.grid}x{p.grid}")
        return _conv_vae(p)
