"""The bundled policy: a small language-conditioned BC model that trains on a CPU in minutes.

Each camera (64x64) goes through its own 3-layer CNN whose feature maps are FiLM-modulated by the
frozen sentence embedding of the instruction (so one network can do many tasks, and the
instruction changes *what it looks at*, not only the head). Camera features, the normalised state
and the projected text feed an MLP that predicts a chunk of future normalised actions. At run
time the chunk is executed open-loop for ``n_action_steps`` or, with ``temporal_ensemble`` set,
blended ACT-style over overlapping predictions.

Two image encoders (``BundledConfig.encoder``):

* ``film``: strided convs down to a 4x4 map, flattened into a linear layer (the original one;
  checkpoints without an ``encoder`` key are this);
* ``spatial_softmax``: a 4x4 patchify stem then stride-1 convs that keep a 16x16 map, a 1x1 conv to
  ``keypoints`` heatmaps and a spatial softmax with a learnable temperature giving each heatmap's
  expected (x, y) plus its max activation (robomimic / diffusion-policy style keypoints). FiLM
  modulates every trunk layer as in ``film``. ``coord_conv`` adds two coordinate input channels.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsr_curate.errors import DataError, HsrError

POLICY_TYPE = "bundled"
FORMAT_VERSION = 1
ENCODERS = ("film", "spatial_softmax")
# spatial_softmax keeps 16x16 maps, so its middle layer is narrower to stay ~1.4x the film cost
DEFAULT_CHANNELS: dict[str, tuple[int, ...]] = {"film": (32, 64, 64), "spatial_softmax": (32, 32, 64)}


@dataclass
class BundledConfig:
    """Architecture and execution settings, stored in ``policy.json``."""

    state_dim: int
    action_dim: int
    cameras: list[str] = field(default_factory=list)  # canonical names, e.g. "images.image"
    camera_keys: list[str] = field(default_factory=list)  # dataset / observation keys
    state_key: str = "observation.state"
    image_size: int = 64
    chunk: int = 10
    text_model: str | None = None
    text_dim: int = 384
    channels: tuple[int, ...] | None = None  # None: DEFAULT_CHANNELS[encoder]
    feat_dim: int = 128
    hidden: int = 256
    n_action_steps: int | None = None  # None: chunk // 2
    temporal_ensemble: float | None = None  # ACT's m; None: open-loop chunks
    encoder: str = "film"  # "film" | "spatial_softmax" (a checkpoint without the key is "film")
    keypoints: int = 32  # spatial_softmax: heatmaps per camera
    coord_conv: bool = False  # spatial_softmax: append x/y coordinate channels to the input image

    def __post_init__(self) -> None:
        if self.encoder not in ENCODERS:
            raise HsrError(
                f"policy config: unknown encoder '{self.encoder}' (expected one of {', '.join(ENCODERS)})"
            )
        self.channels = tuple(self.channels) if self.channels else DEFAULT_CHANNELS[self.encoder]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BundledConfig:
        return cls(**dict(d))


@dataclass
class Normalizer:
    """Mean/std of state and action from the training data (std floored so constant dims stay finite)."""

    state_mean: np.ndarray
    state_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    @classmethod
    def fit(cls, state: np.ndarray, action: np.ndarray, eps: float = 1e-2) -> Normalizer:
        return cls(
            state.mean(0).astype(np.float32),
            np.maximum(state.std(0), eps).astype(np.float32),
            action.mean(0).astype(np.float32),
            np.maximum(action.std(0), eps).astype(np.float32),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "state": {"mean": self.state_mean.tolist(), "std": self.state_std.tolist()},
            "action": {"mean": self.action_mean.tolist(), "std": self.action_std.tolist()},
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Normalizer:
        f = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
        return cls(f(d["state"]["mean"]), f(d["state"]["std"]), f(d["action"]["mean"]), f(d["action"]["std"]))


def build_model(cfg: BundledConfig):
    """The torch module (built lazily so importing this file does not import torch)."""
    import torch
    from torch import nn

    spatial = cfg.encoder == "spatial_softmax"
    stride = 4 if spatial else 4 * 2 ** (len(cfg.channels) - 1)
    if cfg.cameras and cfg.image_size % stride:
        raise HsrError(f"policy config: image_size {cfg.image_size} must be a multiple of {stride}")

    def film_layers(module: nn.Module, in_ch: int, strided: bool) -> None:
        chans = (in_ch, *cfg.channels)
        # a 4x4/stride-4 patchify stem, then 3x3 convs (stride 2 in film): 2-4x cheaper on a CPU
        # than stride-2 convs all the way at the same accuracy on 64x64 tabletop images
        module.convs = nn.ModuleList(
            nn.Conv2d(chans[i], chans[i + 1], 4, stride=4)
            if i == 0
            else nn.Conv2d(chans[i], chans[i + 1], 3, stride=2 if strided else 1, padding=1)
            for i in range(len(cfg.channels))
        )
        module.norms = nn.ModuleList(nn.GroupNorm(8, c) for c in cfg.channels)
        module.films = nn.ModuleList(nn.Linear(cfg.feat_dim, 2 * c) for c in cfg.channels)

    def run_film(module: nn.Module, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        for conv, norm, film in zip(module.convs, module.norms, module.films, strict=True):
            gamma, beta = film(text).unsqueeze(-1).unsqueeze(-1).chunk(2, dim=1)
            x = torch.relu(norm(conv(x)) * (1 + gamma) + beta)
        return x

    class FiLMEncoder(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            film_layers(self, 3, strided=True)
            side = cfg.image_size // stride
            self.out = nn.Linear(cfg.channels[-1] * side * side, cfg.feat_dim)

        def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
            return torch.relu(self.out(run_film(self, x, text).flatten(1)))

    class SpatialSoftmaxEncoder(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            film_layers(self, 3 + 2 * cfg.coord_conv, strided=False)
            self.keypoint = nn.Conv2d(cfg.channels[-1], cfg.keypoints, 1)
            self.log_temp = nn.Parameter(torch.zeros(()))  # softmax temperature = exp(log_temp)
            side = cfg.image_size // stride
            lin = torch.linspace(-1.0, 1.0, side)
            self.register_buffer("pos_x", lin.repeat(side), persistent=False)  # [side*side], x fastest
            self.register_buffer("pos_y", lin.repeat_interleave(side), persistent=False)
            if cfg.coord_conv:
                full = torch.linspace(-1.0, 1.0, cfg.image_size)
                grid = torch.stack([full.view(1, -1).expand(cfg.image_size, -1),
                                    full.view(-1, 1).expand(-1, cfg.image_size)])  # fmt: skip
                self.register_buffer("coords", grid[None], persistent=False)
            self.out = nn.Linear(3 * cfg.keypoints, cfg.feat_dim)

        def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
            if cfg.coord_conv:
                x = torch.cat([x, self.coords.expand(len(x), -1, -1, -1)], dim=1)
            maps = self.keypoint(run_film(self, x, text)).flatten(2)  # [B, K, side*side]
            attn = torch.softmax(maps / self.log_temp.exp(), dim=-1)
            kx, ky = attn @ self.pos_x, attn @ self.pos_y  # expected coordinates [B, K]
            return torch.relu(self.out(torch.cat([kx, ky, maps.amax(-1)], dim=-1)))

    Encoder = SpatialSoftmaxEncoder if spatial else FiLMEncoder

    class BundledNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.text = nn.Sequential(nn.Linear(cfg.text_dim, cfg.feat_dim), nn.ReLU())
            self.encoders = nn.ModuleList(Encoder() for _ in cfg.cameras)
            self.state = nn.Sequential(nn.Linear(cfg.state_dim, 64), nn.ReLU())
            width = cfg.feat_dim * (len(cfg.cameras) + 1) + 64
            self.head = nn.Sequential(
                nn.Linear(width, cfg.hidden),
                nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.hidden),
                nn.ReLU(),
                nn.Linear(cfg.hidden, cfg.chunk * cfg.action_dim),
            )

        def forward(self, images: torch.Tensor, state: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
            """images float [B, cams, 3, H, W] in [-0.5, 0.5]; state normalised; text [B, text_dim]."""
            t = self.text(text)
            feats = [enc(images[:, i], t) for i, enc in enumerate(self.encoders)]
            h = torch.cat([*feats, self.state(state), t], dim=-1)
            return self.head(h).view(-1, cfg.chunk, cfg.action_dim)

    return BundledNet()


def chunk_loss(pred, target, valid, kind: str = "l1"):
    """Per-sample BC loss: mean over valid chunk steps and action dims (padded steps ignored)."""
    err = (pred - target).abs() if kind == "l1" else (pred - target) ** 2
    per_step = err.mean(-1) * valid
    return per_step.sum(-1) / valid.sum(-1).clamp(min=1)


# ---- checkpoints --------------------------------------------------------------------------------
def save_checkpoint(
    out: Path, model, cfg: BundledConfig, norm: Normalizer, extra: dict | None = None
) -> None:
    """Write ``policy.json``, ``model.safetensors``, ``normalization.json`` into an existing dir."""
    from safetensors.torch import save_file

    out = Path(out)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(state, str(out / "model.safetensors"))
    meta = {"type": POLICY_TYPE, "format_version": FORMAT_VERSION, "config": asdict(cfg), **(extra or {})}
    (out / "policy.json").write_text(json.dumps(meta, indent=2, default=str))
    (out / "normalization.json").write_text(json.dumps(norm.to_json(), indent=2))


def read_checkpoint(path: Path) -> tuple[Any, BundledConfig, Normalizer, dict]:
    """(model in eval mode, config, normaliser, policy.json) of a bundled checkpoint dir."""
    from safetensors.torch import load_file

    path = Path(path)
    pj = path / "policy.json"
    if not pj.is_file():
        raise DataError(f"{pj}: checkpoint has no policy.json")
    meta = json.loads(pj.read_text())
    if meta.get("type") != POLICY_TYPE:
        raise DataError(f"{pj}: field 'type' is {meta.get('type')!r}, expected '{POLICY_TYPE}'")
    for name in ("model.safetensors", "normalization.json"):
        if not (path / name).is_file():
            raise DataError(f"{path / name}: missing from checkpoint")
    try:
        cfg = BundledConfig.from_dict(meta["config"])
    except (KeyError, TypeError) as e:
        raise DataError(f"{pj}: field 'config' is invalid ({e})") from e
    norm = Normalizer.from_json(json.loads((path / "normalization.json").read_text()))
    model = build_model(cfg)
    model.load_state_dict(load_file(str(path / "model.safetensors")))
    model.eval()
    return model, cfg, norm, meta


class BundledPolicy:
    """Implements the sim's ``Policy`` protocol: ``reset()``, ``act(obs, instruction) -> action[7]``."""

    def __init__(self, model, cfg: BundledConfig, norm: Normalizer) -> None:
        self.model, self.cfg, self.norm = model, cfg, norm
        self._text: dict[str, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        self._queue: list[np.ndarray] = []
        self._history: list[tuple[int, np.ndarray]] = []  # (step predicted at, chunk)
        self._t = 0

    def _embed(self, instruction: str) -> np.ndarray:
        if instruction not in self._text:
            from hsr_curate.text import get_embedder

            self._text[instruction] = get_embedder(self.cfg.text_model).embed([instruction])[0]
        return self._text[instruction]

    def predict_chunk(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        """Denormalised action chunk ``[chunk, action_dim]`` for one observation."""
        import torch

        c = self.cfg
        if c.state_key not in obs:
            raise HsrError(f"observation has no '{c.state_key}' (keys: {sorted(obs)})")
        state = (np.asarray(obs[c.state_key], np.float32) - self.norm.state_mean) / self.norm.state_std
        imgs = []
        for key in c.camera_keys:
            if key not in obs:
                raise HsrError(f"observation has no camera '{key}' (keys: {sorted(obs)})")
            im = torch.from_numpy(np.ascontiguousarray(obs[key])).permute(2, 0, 1).float()
            if im.shape[-1] != c.image_size or im.shape[-2] != c.image_size:
                im = torch.nn.functional.interpolate(im[None], size=(c.image_size,) * 2, mode="bilinear")[0]
            imgs.append(im / 255.0 - 0.5)
        images = torch.stack(imgs)[None] if imgs else torch.zeros(1, 0, 3, c.image_size, c.image_size)
        with torch.no_grad():
            pred = self.model(
                images, torch.from_numpy(state)[None], torch.from_numpy(self._embed(instruction))[None]
            )
        return pred[0].numpy() * self.norm.action_std + self.norm.action_mean

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        c = self.cfg
        if c.temporal_ensemble is not None:
            self._history.append((self._t, self.predict_chunk(obs, instruction)))
            self._history = [(t0, ch) for t0, ch in self._history if self._t - t0 < c.chunk]
            acts = np.stack([ch[self._t - t0] for t0, ch in self._history])  # oldest first
            w = np.exp(-c.temporal_ensemble * np.arange(len(acts)))
            action = (w[:, None] * acts).sum(0) / w.sum()
        else:
            if not self._queue:
                n = c.n_action_steps or max(1, c.chunk // 2)
                self._queue = list(self.predict_chunk(obs, instruction)[:n])
            action = self._queue.pop(0)
        self._t += 1
        return np.asarray(action, dtype=np.float32)


def load_checkpoint(path: str | Path) -> BundledPolicy:
    """Entry point for ``hsr_curate.sim.policy.load_policy`` (``policy.json`` type "bundled")."""
    model, cfg, norm, _ = read_checkpoint(Path(path))
    return BundledPolicy(model, cfg, norm)
