"""The bundled policy's training loop: phased, mixture-sampled, checkpointed, resumable, seeded.

One :class:`Pool` holds every frame a run uses (all phases), normalised once with one set of
statistics so the phases of a two-stage run share a normaliser. A :class:`Phase` is a number of
steps over a weighted mixture of frame subsets of the pool (e.g. 50 % target / 50 % retrieved).
Every random draw (init, sampling, augmentation) comes from seeded generators whose state is saved
with each checkpoint, so an interrupted run resumed from ``checkpoints/last`` ends bit-identical to
an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hsr_curate.config import TrainConfig, config_default
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import atomic_dir
from hsr_curate.train.data import FrameData
from hsr_curate.train.policy import BundledConfig, Normalizer, build_model, chunk_loss, save_checkpoint


@dataclass
class Phase:
    """``steps`` optimiser steps over a mixture of pool subsets: ``parts`` = [(frame indices, weight)].

    ``frame_weights`` (one per part, None = uniform) weight frames *within* a part, e.g. IWR's
    importance weights; the part's share of each batch is still its mixture weight.
    """

    name: str
    steps: int
    parts: list[tuple[np.ndarray, float]]
    frame_weights: list[np.ndarray | None] | None = None


@dataclass
class FitOptions:
    """How ``fit`` trains; the settings a user can change default to ``TrainConfig``'s (one place)."""

    batch_size: int = config_default(TrainConfig, "batch_size")
    lr: float = config_default(TrainConfig, "lr")
    weight_decay: float = 1e-4
    seed: int = config_default(TrainConfig, "seed")
    augment: bool = config_default(TrainConfig, "augment")
    shift_pad: int = config_default(TrainConfig, "shift_pad")  # random-shift pixels (each side)
    state_noise: float = config_default(TrainConfig, "state_noise")  # std on the normalised state
    save_every: int = config_default(TrainConfig, "save_every")
    loss: str = "l1"
    log_every: int = 50


class Pool:
    """Frames as torch tensors: uint8 images, normalised state/action, text embeddings per task."""

    def __init__(self, frames: FrameData, norm: Normalizer, text: np.ndarray, chunk: int) -> None:
        import torch

        self.frames = frames
        self.images = torch.from_numpy(frames.images)
        self.state = torch.from_numpy((frames.state - norm.state_mean) / norm.state_std).float()
        self.action = torch.from_numpy((frames.action - norm.action_mean) / norm.action_std).float()
        self.task = torch.from_numpy(frames.task_index)
        self.ep_end = torch.from_numpy(frames.ep_end)
        self.text = torch.from_numpy(np.asarray(text, dtype=np.float32))
        self.chunk = chunk

    def __len__(self) -> int:
        return len(self.state)

    def batch(self, idx, gen=None, augment: bool = False, pad: int = 4, state_noise: float = 0.0):
        """(images, state, text, target chunk, valid mask) for frame indices ``idx`` (a LongTensor).

        ``state_noise``: Gaussian noise (in normalised units) on the state inputs, the low-dimensional
        counterpart of image augmentation: the policy must act well *near* the demonstrated states,
        not only on them.
        """
        import torch

        if self.images.shape[1]:
            images = self.images[idx].float().div_(255.0).sub_(0.5)
            if augment:
                images = random_shift(images, gen, pad)
        else:  # a lowdim pool: no camera to index
            images = self.images.new_empty((len(idx), *self.images.shape[1:]), dtype=torch.float32)
        state = self.state[idx]
        if augment and state_noise > 0:
            state = state + state_noise * torch.randn(state.shape, generator=gen)
        steps = idx[:, None] + torch.arange(self.chunk)[None, :]
        end = self.ep_end[idx][:, None]
        valid = (steps < end).float()
        target = self.action[torch.minimum(steps, end - 1)]
        return images, state, self.text[self.task[idx]], target, valid


def random_shift(images, gen, pad: int = 4):
    """DrQ's random-shift augmentation: replicate-pad by ``pad`` and crop back at a random offset."""
    import torch

    b, c, ch, h, w = images.shape
    x = torch.nn.functional.pad(images.view(b, c * ch, h, w), (pad,) * 4, mode="replicate")
    dx = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    dy = torch.randint(0, 2 * pad + 1, (b,), generator=gen)
    rows = (dy[:, None] + torch.arange(h)[None]).view(b, 1, h, 1).expand(b, c * ch, h, w + 2 * pad)
    x = x.gather(2, rows)
    cols = (dx[:, None] + torch.arange(w)[None]).view(b, 1, 1, w).expand(b, c * ch, h, w)
    return x.gather(3, cols).view(b, c, ch, h, w)


def make_optimizer(model, opts: FitOptions):
    """AdamW, fused into one kernel where torch has it for this device: on a small MLP the
    per-parameter Python loop of the default implementation costs as much as the backward pass."""
    import torch

    params = list(model.parameters())
    try:
        return torch.optim.AdamW(params, lr=opts.lr, weight_decay=opts.weight_decay, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - torch without a fused CPU AdamW
        return torch.optim.AdamW(params, lr=opts.lr, weight_decay=opts.weight_decay)


def _lr_lambda(steps: int) -> Callable[[int], float]:
    warm = max(1, min(100, steps // 10))

    def f(i: int) -> float:
        if i < warm:
            return (i + 1) / warm
        p = (i - warm) / max(1, steps - warm)
        return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, p)))

    return f


@dataclass
class FitResult:
    model: object
    log: list[dict] = field(default_factory=list)
    steps_done: int = 0
    seconds: float = 0.0
    samples_per_s: float = 0.0
    resumed_from: int | None = None
    finished: bool = True


def _draw(idx, p, m: int, gen):
    """``m`` of ``idx``: uniformly, or by the per-frame probabilities ``p``."""
    import torch

    if p is None:
        return idx[torch.randint(0, len(idx), (m,), generator=gen)]
    return idx[torch.multinomial(p, m, replacement=True, generator=gen)]


def _sample(parts: list[tuple], n: int, gen):
    """``n`` pool indices: a part per sample by its weight, then a frame within it
    (``parts`` = [(indices, weight, per-frame probabilities or None)])."""
    import torch

    if len(parts) == 1:
        return _draw(parts[0][0], parts[0][2], n, gen)
    w = torch.tensor([p[1] for p in parts], dtype=torch.float64)
    which = torch.multinomial(w / w.sum(), n, replacement=True, generator=gen)
    out = torch.empty(n, dtype=torch.long)
    for k, (idx, _, p) in enumerate(parts):
        sel = which == k
        m = int(sel.sum())
        if m:
            out[sel] = _draw(idx, p, m, gen)
    return out


def fit(
    pool: Pool,
    phases: list[Phase],
    cfg: BundledConfig,
    norm: Normalizer,
    opts: FitOptions,
    work_dir: Path,
    init_state: dict | None = None,
    on_step: Callable[[int, int, float], None] | None = None,
    stop_after: int | None = None,
) -> FitResult:
    """Train through ``phases`` in order; checkpoint to ``work_dir/checkpoints/last`` every
    ``opts.save_every`` steps and at the end; resume from it when present.

    ``stop_after`` ends this call after that many global steps (a checkpoint is written), as a
    time-boxed or interrupted run would; calling again resumes.
    """
    import torch
    from safetensors.torch import load_file

    torch.manual_seed(opts.seed)
    model = build_model(cfg)
    if init_state is not None:
        model.load_state_dict(init_state)
    gen = torch.Generator().manual_seed(opts.seed + 1)

    def probs(fw):
        return None if fw is None else torch.from_numpy(np.asarray(fw, np.float64) / np.sum(fw))

    parts = [
        [
            (torch.from_numpy(np.asarray(i, dtype=np.int64)), float(w), probs(fw))
            for (i, w), fw in zip(s.parts, s.frame_weights or [None] * len(s.parts), strict=True)
        ]
        for s in phases
    ]
    for s, ps in zip(phases, parts, strict=True):
        if s.steps > 0 and not any(len(i) for i, _, _ in ps):
            raise ValueError(f"phase '{s.name}' has no frames")
        ps[:] = [(i, w, p) for i, w, p in ps if len(i) and w > 0]
    bounds = np.cumsum([0] + [s.steps for s in phases])
    total = int(bounds[-1])
    ckpt = Path(work_dir) / "checkpoints" / "last"
    step, log, resumed = 0, [], None
    opt_state = sched_state = None
    saved_phase, running = -1, None
    if (ckpt / "trainer.pt").is_file():
        saved = torch.load(ckpt / "trainer.pt", weights_only=False)
        model.load_state_dict(load_file(str(ckpt / "model.safetensors")))
        step, log, resumed = int(saved["step"]), list(saved["log"]), int(saved["step"])
        gen.set_state(saved["gen"])
        opt_state, sched_state = saved["optimizer"], saved["scheduler"]
        saved_phase, running = int(saved["stage"]), saved["running"]  # on-disk key: "stage"

    def save() -> None:
        with atomic_dir(ckpt, overwrite=True) as tmp:
            save_checkpoint(tmp, model, cfg, norm, {"step": step})
            torch.save(
                {
                    "step": step,
                    "stage": si,
                    "running": running,
                    "log": log,
                    "gen": gen.get_state(),
                    "optimizer": opt.state_dict(),
                    "scheduler": sched.state_dict(),
                },
                tmp / "trainer.pt",
            )

    t0, done_here, si = time.perf_counter(), 0, 0
    model.train()
    for si, phase in enumerate(phases):
        hi = int(bounds[si + 1])
        if step >= hi or phase.steps == 0:
            continue
        opt = make_optimizer(model, opts)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(phase.steps))
        if opt_state is not None and saved_phase == si:  # resuming inside this phase
            opt.load_state_dict(opt_state)
            sched.load_state_dict(sched_state)
        else:
            running = None
        opt_state = None
        while step < hi:
            idx = _sample(parts[si], opts.batch_size, gen)
            images, state, text, target, valid = pool.batch(
                idx, gen, augment=opts.augment, pad=opts.shift_pad, state_noise=opts.state_noise
            )
            loss = chunk_loss(model(images, state, text), target, valid, opts.loss).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0, foreach=True)
            opt.step()
            sched.step()
            step += 1
            done_here += 1
            lv = loss.item()
            if not math.isfinite(lv):  # before any save: a NaN policy is never checkpointed
                raise HsrError(
                    f"train: the loss is {lv} at step {step} (phase '{phase.name}'): non-finite data, or a "
                    "learning rate too high for it; no checkpoint of this step was written"
                )
            running = lv if running is None else 0.95 * running + 0.05 * lv
            if step % opts.log_every == 0 or step == hi:
                log.append({"step": step, "stage": phase.name, "loss": round(running, 6)})
            if on_step is not None:
                on_step(step, total, running)
            if (
                step % opts.save_every == 0
                or step == total
                or (stop_after is not None and step >= stop_after)
            ):
                save()
            if stop_after is not None and step >= stop_after and step < total:
                secs = time.perf_counter() - t0
                model.eval()
                return FitResult(
                    model,
                    log,
                    step,
                    secs,
                    done_here * opts.batch_size / max(secs, 1e-9),
                    resumed,
                    finished=False,
                )
    secs = time.perf_counter() - t0
    model.eval()
    return FitResult(model, log, step, secs, done_here * opts.batch_size / max(secs, 1e-9), resumed)


def per_frame_loss(
    model, pool: Pool, indices: np.ndarray, batch_size: int = 512, loss: str = "l1"
) -> np.ndarray:
    """Per-frame BC loss (no augmentation, eval mode) for ``indices`` of ``pool``."""
    import torch

    out = np.empty(len(indices), dtype=np.float64)
    model.eval()
    with torch.no_grad():
        for s in range(0, len(indices), batch_size):
            idx = torch.from_numpy(np.asarray(indices[s : s + batch_size], dtype=np.int64))
            images, state, text, target, valid = pool.batch(idx)
            out[s : s + len(idx)] = chunk_loss(model(images, state, text), target, valid, loss).numpy()
    return out


def write_log(path: Path, log: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in log))
