"""The bundled policy: a small language-conditioned BC model that trains on a CPU in minutes.

Each camera (64x64) goes through its own 3-layer CNN whose feature maps are FiLM-modulated by the
frozen sentence embedding of the instruction (so one network can do many tasks, and the
instruction changes *what it looks at*, not only the head). Camera features, the normalised state
and the projected text feed an MLP that predicts a chunk of future normalised actions. At run
time the chunk is executed open-loop for ``n_action_steps`` or, with ``temporal_ensemble`` set,
blended ACT-style over overlapping predictions.

Two observation kinds (``BundledConfig.obs``):

* ``image`` (the GPU path): cameras + state, the encoders below;
* ``lowdim`` (the CPU path): state + privileged object state (``observation.environment_state``)
  + the projected instruction embedding through an MLP (``layers`` hidden layers; train's lowdim
  default is 3). ~100x cheaper per sample than the two-camera image model, which is what lets the
  paper's full protocol run on two CPU cores.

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
OBS_KINDS = ("image", "lowdim")
ENCODERS = ("film", "spatial_softmax")
#: batched inference pads every forward to a multiple of this many rows: BLAS/oneDNN pick other
#: kernels for other row counts, and an episode's actions must not depend on how many environments
#: were stepped next to it (``sim eval --num-envs``). Measured: 64 rows make the MLP
#: batch-invariant, 16 the CNN (``tests/sim/test_batched_eval.py``).
BATCH_BLOCK = {"lowdim": 64, "image": 16}
# spatial_softmax keeps 16x16 maps, so its middle layer is narrower to stay ~1.4x the film cost
DEFAULT_CHANNELS: dict[str, tuple[int, ...]] = {"film": (32, 64, 64), "spatial_softmax": (32, 32, 64)}


@dataclass
class BundledConfig:
    """Architecture and execution settings, stored in ``policy.json``.

    The defaults here are the checkpoint format's: what a ``policy.json`` without the key means
    (older checkpoints), so they stay literals. New runs set every field from ``TrainConfig``
    (``train`` and ``score`` both), whose defaults are the ones a user changes.
    """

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
    obs: str = "image"  # "image" | "lowdim" (a checkpoint without the key is "image")
    env_state_key: str | None = None  # lowdim: appended to the state (observation.environment_state)
    layer_norm: bool = False  # lowdim: LayerNorm after each hidden layer
    layers: int = 2  # lowdim: hidden layers of the MLP

    def __post_init__(self) -> None:
        if self.obs not in OBS_KINDS:
            raise HsrError(
                f"policy config: unknown obs '{self.obs}' (expected one of {', '.join(OBS_KINDS)})"
            )
        if self.obs == "lowdim" and self.cameras:
            raise HsrError("policy config: a lowdim policy reads no camera")
        if self.encoder not in ENCODERS:
            raise HsrError(
                f"policy config: unknown encoder '{self.encoder}' (expected one of {', '.join(ENCODERS)})"
            )
        self.channels = tuple(self.channels) if self.channels else DEFAULT_CHANNELS[self.encoder]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BundledConfig:
        return cls(**dict(d))

    @property
    def observation_keys(self) -> list[str]:
        """The observation keys this policy reads (what an environment must provide)."""
        return [self.state_key, *([self.env_state_key] if self.env_state_key else []), *self.camera_keys]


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
    if cfg.obs == "lowdim":
        return _build_lowdim(cfg)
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


def _build_lowdim(cfg: BundledConfig):
    """State (+ environment state) and the projected instruction through ``layers`` hidden layers."""
    import torch
    from torch import nn

    class LowDimNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.text = nn.Sequential(nn.Linear(cfg.text_dim, cfg.feat_dim), nn.ReLU())
            norm = (lambda: nn.LayerNorm(cfg.hidden)) if cfg.layer_norm else nn.Identity
            widths = [cfg.state_dim + cfg.feat_dim] + [cfg.hidden] * cfg.layers
            body = []
            for a, b in zip(widths[:-1], widths[1:], strict=True):
                body += [nn.Linear(a, b), norm(), nn.ReLU()]
            self.head = nn.Sequential(*body, nn.Linear(cfg.hidden, cfg.chunk * cfg.action_dim))

        def forward(self, images: torch.Tensor, state: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
            """``images`` is unused (zero cameras); state normalised; text [B, text_dim]."""
            h = torch.cat([state, self.text(text)], dim=-1)
            return self.head(h).view(-1, cfg.chunk, cfg.action_dim)

    return LowDimNet()


def chunk_loss(pred, target, valid, kind: str = "l1"):
    """Per-sample BC loss: mean over valid chunk steps and action dims (padded steps ignored)."""
    err = (pred - target).abs() if kind == "l1" else (pred - target) ** 2
    per_step = err.mean(-1) * valid
    return per_step.sum(-1) / valid.sum(-1).clamp(min=1)


# ---- checkpoints --------------------------------------------------------------------------------
#: what a bundled checkpoint dir holds (everything else there, e.g. run.json, describes the run)
CHECKPOINT_FILES = ("policy.json", "model.safetensors", "normalization.json")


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


def read_checkpoint_config(path: Path) -> tuple[BundledConfig, dict]:
    """(config, policy.json) of a bundled checkpoint dir, without building the model: the checks
    :func:`read_checkpoint` makes (every file there, the type, the config), each a line naming the
    file and field."""
    path = Path(path)
    pj = path / "policy.json"
    if not pj.is_file():
        raise DataError(f"{pj}: checkpoint has no policy.json")
    try:
        meta = json.loads(pj.read_text())
    except ValueError as e:
        raise DataError(f"{pj}: not valid JSON ({e})") from e
    kind = meta.get("type") if isinstance(meta, dict) else None
    if kind != POLICY_TYPE:
        raise DataError(f"{pj}: field 'type' is {kind!r}, expected '{POLICY_TYPE}'")
    for name in CHECKPOINT_FILES[1:]:
        if not (path / name).is_file():
            raise DataError(f"{path / name}: missing from checkpoint")
    try:
        return BundledConfig.from_dict(meta["config"]), meta
    except (KeyError, TypeError) as e:
        raise DataError(f"{pj}: field 'config' is invalid ({e})") from e


def read_checkpoint(path: Path) -> tuple[Any, BundledConfig, Normalizer, dict]:
    """(model in eval mode, config, normaliser, policy.json) of a bundled checkpoint dir."""
    from safetensors.torch import load_file

    path = Path(path)
    cfg, meta = read_checkpoint_config(path)
    norm = Normalizer.from_json(json.loads((path / "normalization.json").read_text()))
    model = build_model(cfg)
    model.load_state_dict(load_file(str(path / "model.safetensors")))
    model.eval()
    return model, cfg, norm, meta


@dataclass
class _Slot:
    """Per-environment execution state: the open-loop queue, or the ensembling history."""

    queue: list[np.ndarray] = field(default_factory=list)
    history: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (step predicted at, chunk)
    t: int = 0


class BundledPolicy:
    """The sim's ``Policy`` protocol (``reset``, ``act``) and its batched form (``reset_slots``,
    ``act_batch``): one forward for every environment that needs a new chunk.

    Every forward is padded to a multiple of :data:`BATCH_BLOCK` rows, so an environment's actions
    are bit-identical whether it was stepped alone or beside others.
    """

    def __init__(self, model, cfg: BundledConfig, norm: Normalizer) -> None:
        self.model, self.cfg, self.norm = model, cfg, norm
        self._text: dict[str, np.ndarray] = {}
        self.reset()

    @property
    def camera_keys(self) -> list[str]:
        """Cameras the environment must render (none for a lowdim policy)."""
        return list(self.cfg.camera_keys)

    def reset(self) -> None:
        self.reset_slots(1)

    def reset_slots(self, n: int) -> None:
        """Forget every environment's state; ``n`` environments from now on."""
        self._slots = [_Slot() for _ in range(n)]

    def reset_slot(self, i: int) -> None:
        """A new episode starts in environment ``i``."""
        self._slots[i] = _Slot()

    def _embed(self, instruction: str) -> np.ndarray:
        if instruction not in self._text:
            from hsr_curate.text import get_embedder

            self._text[instruction] = get_embedder(self.cfg.text_model).embed([instruction])[0]
        return self._text[instruction]

    def _state(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        c = self.cfg
        parts = []
        for key in (c.state_key, *([c.env_state_key] if c.env_state_key else [])):
            if key not in obs:
                raise HsrError(f"observation has no '{key}' (keys: {sorted(obs)})")
            parts.append(np.asarray(obs[key], np.float32).reshape(-1))
        state = np.concatenate(parts) if len(parts) > 1 else parts[0]
        return (state - self.norm.state_mean) / self.norm.state_std

    def _images(self, obs: dict[str, np.ndarray]):
        import torch

        c = self.cfg
        imgs = []
        for key in c.camera_keys:
            if key not in obs:
                raise HsrError(f"observation has no camera '{key}' (keys: {sorted(obs)})")
            im = torch.from_numpy(np.ascontiguousarray(obs[key])).permute(2, 0, 1).float()
            if im.shape[-1] != c.image_size or im.shape[-2] != c.image_size:
                im = torch.nn.functional.interpolate(im[None], size=(c.image_size,) * 2, mode="bilinear")[0]
            imgs.append(im / 255.0 - 0.5)
        return torch.stack(imgs) if imgs else torch.zeros(0, 3, c.image_size, c.image_size)

    def predict_chunks(self, obs: list[dict[str, np.ndarray]], instructions: list[str]) -> np.ndarray:
        """Denormalised action chunks ``[n, chunk, action_dim]``, one batched forward per block."""
        import torch

        n = len(obs)
        images = torch.stack([self._images(o) for o in obs])
        state = torch.from_numpy(np.stack([self._state(o) for o in obs]))
        text = torch.from_numpy(np.stack([self._embed(t) for t in instructions]))
        block = BATCH_BLOCK[self.cfg.obs]
        pad = -n % block
        if pad:
            images = torch.cat([images, images.new_zeros((pad, *images.shape[1:]))])
            state = torch.cat([state, state.new_zeros((pad, state.shape[1]))])
            text = torch.cat([text, text.new_zeros((pad, text.shape[1]))])
        outs = []
        with torch.no_grad():
            for i in range(0, n + pad, block):
                outs.append(self.model(images[i : i + block], state[i : i + block], text[i : i + block]))
        pred = torch.cat(outs)[:n].numpy()
        return pred * self.norm.action_std + self.norm.action_mean

    def predict_chunk(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        """Denormalised action chunk ``[chunk, action_dim]`` for one observation."""
        return self.predict_chunks([obs], [instruction])[0]

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        return self.act_batch([0], [obs], [instruction])[0]

    def act_batch(
        self, slots: list[int], obs: list[dict[str, np.ndarray]], instructions: list[str]
    ) -> np.ndarray:
        """The next action ``[len(slots), action_dim]`` of each environment in ``slots``."""
        c = self.cfg
        states = [self._slots[i] for i in slots]
        need = [k for k, s in enumerate(states) if c.temporal_ensemble is not None or not s.queue]
        if need:
            chunks = self.predict_chunks([obs[k] for k in need], [instructions[k] for k in need])
            for k, chunk in zip(need, chunks, strict=True):
                s = states[k]
                if c.temporal_ensemble is not None:
                    s.history.append((s.t, chunk))
                else:
                    s.queue = list(chunk[: c.n_action_steps or max(1, c.chunk // 2)])
        actions = []
        for s in states:
            if c.temporal_ensemble is not None:
                s.history = [(t0, ch) for t0, ch in s.history if s.t - t0 < c.chunk]
                acts = np.stack([ch[s.t - t0] for t0, ch in s.history])  # oldest first
                w = np.exp(-c.temporal_ensemble * np.arange(len(acts)))
                actions.append((w[:, None] * acts).sum(0) / w.sum())
            else:
                actions.append(s.queue.pop(0))
            s.t += 1
        return np.asarray(actions, dtype=np.float32)


def load_checkpoint(path: str | Path) -> BundledPolicy:
    """Entry point for ``hsr_curate.sim.policy.load_policy`` (``policy.json`` type "bundled")."""
    model, cfg, norm, _ = read_checkpoint(Path(path))
    return BundledPolicy(model, cfg, norm)
