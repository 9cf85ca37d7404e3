"""Training throughput of the bundled policy (samples/s): the image variants next to the lowdim one.

Runs the trainer's own loop (``hsr_curate.train.trainer.fit``: mixture sampling, augmentation,
forward, backward, AdamW, scheduler) on an in-memory pool of random frames shaped like the embedded
benchmark's (two 64x64 cameras, state 8, environment state as ``hsr_curate.sim.layout``, action 7),
so it measures the model and the loop, not disk I/O. Each variant uses the batch size its
``TrainConfig`` defaults give it. The last line runs two lowdim trainings side by side, one thread
each, the way ``bench --jobs 2`` does.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/train_speed.py [--steps 300] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402


def _pool(n: int, cams: int, state_dim: int, chunk: int):
    from hsr_curate.train.data import FrameData, _episode_ends
    from hsr_curate.train.policy import Normalizer
    from hsr_curate.train.trainer import Pool

    rng = np.random.default_rng(0)
    episode = np.repeat(np.arange(n // 100 + 1), 100)[:n]
    fd = FrameData(
        images=rng.integers(0, 255, (n, cams, 3, 64, 64), dtype=np.uint8),
        state=rng.normal(size=(n, state_dim)).astype(np.float32),
        action=rng.normal(size=(n, 7)).astype(np.float32),
        task_index=rng.integers(0, 10, n),
        tasks=[f"task {i}" for i in range(10)],
        episode=episode,
        ep_end=_episode_ends(episode),
        cameras=[f"images.c{i}" for i in range(cams)],
    )
    norm = Normalizer.fit(fd.state, fd.action)
    return Pool(fd, norm, rng.normal(size=(10, 384)).astype(np.float32), chunk), norm


def measure(obs: str, steps: int, threads: int, encoder: str = "film") -> dict:
    """samples/s of ``steps`` trainer steps (after 20 warm-up steps) for one policy variant."""
    import torch

    from hsr_curate.config import TrainConfig
    from hsr_curate.sim.layout import ENV_STATE_KEY, layout
    from hsr_curate.train.policy import BundledConfig
    from hsr_curate.train.trainer import FitOptions, Phase, fit

    torch.set_num_threads(threads)
    tc = TrainConfig(obs=obs, encoder=encoder)
    lowdim = obs == "lowdim"
    cams = 0 if lowdim else 2
    state_dim = 8 + (layout().dim if lowdim else 0)
    pool, norm = _pool(20000 if lowdim else 4000, cams, state_dim, tc.chunk)
    cfg = BundledConfig(
        state_dim=state_dim, action_dim=7, cameras=[f"images.c{i}" for i in range(cams)], chunk=tc.chunk,
        encoder=encoder, obs=obs, env_state_key=ENV_STATE_KEY if lowdim else None, hidden=tc.hidden,
        layers=tc.layers, layer_norm=tc.layer_norm,
    )  # fmt: skip
    idx = np.arange(len(pool))
    opts = FitOptions(batch_size=tc.batch_size, lr=tc.lr, save_every=10**9, state_noise=tc.state_noise)
    with tempfile.TemporaryDirectory() as d:
        fit(pool, [Phase("warm", 20, [(idx, 1.0)])], cfg, norm, opts, d)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = fit(pool, [Phase("a", steps // 2, [(idx[: len(idx) // 2], 0.5), (idx[len(idx) // 2 :], 0.5)]),
                         Phase("b", steps - steps // 2, [(idx, 1.0)])], cfg, norm, opts, d)  # fmt: skip
        secs = time.perf_counter() - t0
    n_params = sum(p.numel() for p in res.model.parameters())
    return {"samples_per_s": steps * tc.batch_size / secs, "batch": tc.batch_size, "params": n_params}


def _lowdim_job(args: tuple[int, int]) -> float:
    steps, threads = args
    return measure("lowdim", steps, threads)["samples_per_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="Steps per lowdim run (image runs: a fifth).")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    lowdim = "lowdim (state + environment_state + text)"
    runs = [
        (
            "image",
            "film",
            a.steps // 5,
            a.threads,
            "image, film encoder (2 cameras 64x64 + state + FiLM text)",
        ),
        ("image", "spatial_softmax", a.steps // 5, a.threads, "image, spatial_softmax encoder"),
        ("lowdim", "film", a.steps, a.threads, f"{lowdim}, {a.threads} threads"),
        ("lowdim", "film", a.steps, 1, "lowdim, 1 thread"),
    ]
    out = {}
    for obs, enc, steps, threads, label in runs:
        r = measure(obs, steps, threads, enc)
        out[label] = r["samples_per_s"]
        size = f"{r['params'] / 1e6:.2f}M params, batch {r['batch']}"
        print(f"{label}: {r['samples_per_s']:,.0f} samples/s ({size})")
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        t0 = time.perf_counter()
        both = list(pool.map(_lowdim_job, [(a.steps, 1), (a.steps, 1)]))
        wall = time.perf_counter() - t0
    print(f"lowdim, 2 processes x 1 thread side by side: {sum(both):,.0f} samples/s together "
          f"({both[0]:,.0f} + {both[1]:,.0f}; {wall:.1f} s wall incl. start-up)")  # fmt: skip
    image = out[runs[0][4]]
    print(f"ratio lowdim ({a.threads} threads) / image film: {out[runs[2][4]] / image:.1f}x; "
          f"2 lowdim processes / image film: {sum(both) / image:.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
