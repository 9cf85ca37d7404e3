"""Training throughput of the bundled policy (samples/s): each image encoder, and state-only.

Runs the real training step (sampling, augmentation, forward, backward, AdamW) on an in-memory
pool of random frames shaped like the embedded benchmark's (two 64x64 cameras, state 8, action 7),
so it measures the model and the loop, not disk I/O.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/train_speed.py [--steps 60] [--batch 64] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402


def _pool(n: int, cams: int, chunk: int):
    from hsr_curate.train.data import FrameData, _episode_ends
    from hsr_curate.train.policy import Normalizer
    from hsr_curate.train.trainer import Pool

    rng = np.random.default_rng(0)
    episode = np.repeat(np.arange(n // 100 + 1), 100)[:n]
    fd = FrameData(
        images=rng.integers(0, 255, (n, cams, 3, 64, 64), dtype=np.uint8),
        state=rng.normal(size=(n, 8)).astype(np.float32),
        action=rng.normal(size=(n, 7)).astype(np.float32),
        task_index=rng.integers(0, 10, n),
        tasks=[f"task {i}" for i in range(10)],
        episode=episode,
        ep_end=_episode_ends(episode),
        cameras=[f"images.c{i}" for i in range(cams)],
    )
    norm = Normalizer.fit(fd.state, fd.action)
    return Pool(fd, norm, rng.normal(size=(10, 384)).astype(np.float32), chunk), norm


def measure(cams: int, steps: int, batch: int, chunk: int = 10, encoder: str = "film") -> tuple[float, int]:
    import torch

    from hsr_curate.train.policy import BundledConfig, build_model, chunk_loss
    from hsr_curate.train.trainer import random_shift

    pool, _ = _pool(4000, cams, chunk)
    cams_ = [f"images.c{i}" for i in range(cams)]
    cfg = BundledConfig(state_dim=8, action_dim=7, cameras=cams_, chunk=chunk, encoder=encoder)
    model = build_model(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4)
    gen = torch.Generator().manual_seed(0)

    def step() -> None:
        idx = torch.randint(0, len(pool), (batch,), generator=gen)
        images, state, text, target, valid = pool.batch(idx, gen, augment=False)
        if cams:
            images = random_shift(images, gen)
        loss = chunk_loss(model(images, state, text), target, valid).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(5):
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * batch / (time.perf_counter() - t0), n_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    runs = (
        (2, "film", "bundled, film encoder (2 cameras 64x64 + state + FiLM text)"),
        (2, "spatial_softmax", "bundled, spatial_softmax encoder (2 cameras 64x64 + state + FiLM text)"),
        (0, "film", "state-only (+ text)"),
    )
    for cams, encoder, label in runs:
        sps, n = measure(cams, a.steps if cams else a.steps * 5, a.batch, encoder=encoder)
        print(f"{label}: {sps:,.0f} samples/s  ({n / 1e6:.2f}M params, batch {a.batch}, {a.threads} threads)")


if __name__ == "__main__":
    main()
