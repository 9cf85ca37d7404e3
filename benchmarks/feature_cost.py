"""Feature cost per prior frame: BR's behaviour latents vs FR's flow latents vs STRAP's image latents.

Measured side by side in one run on the same prior, each from a cold cache (a fresh
``HSR_CURATE_CACHE``), through the same code ``retrieve`` runs:

- ``total``: what a first retrieval pays per prior frame — fit the encoder (BR: the state-action
  VAE on every frame; FR / STRAP images: decode + featurise a seeded sample of at most
  ``vision.max_train_frames`` frames, fit the frame VAE) and encode every frame into the shard
  store (FR / STRAP: decode the camera, compute flow or resize, encode).
- ``inference``: encoding every frame again with the trained encoder into an empty store (what a
  new prior of the same kind costs once the encoder exists; BR reads two small columns, FR and
  STRAP decode PNG or video frames first).

Ratios are against BR's number of the same kind; the issue's goal is total ≤ 2× BR. Run:

    OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/feature_cost.py [--prior DIR]

Without ``--prior`` it uses ``runs/baseline_quality/prior`` (made by baseline_quality.py) or
generates the prior suite with 2 demos per task at 64 px.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def _prior(path: Path | None) -> Path:
    if path is not None:
        return path
    default = Path("runs/baseline_quality/prior")
    if (default / "meta" / "info.json").is_file():
        return default
    from hsr_curate.sim.generate import generate

    out = Path("runs/feature_cost/prior")
    if not (out / "meta" / "info.json").is_file():
        generate("prior", out, 2, image_size=64, overwrite=True, progress=False)
    return out


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def behaviour(src, cfg, store: Path) -> tuple[float, float, float]:
    """(fit s, encode s, re-encode s) of the behaviour VAE."""
    from hsr_curate.latent.behavior import VAEParams
    from hsr_curate.retrieve.behavior import get_encoder
    from hsr_curate.scale.jobs import PriorShards

    enc, fit = _timed(lambda: get_encoder(src, VAEParams.from_config(cfg)))
    _, encode = _timed(lambda: PriorShards.build(src, enc, store=store / "a").encode())
    _, again = _timed(lambda: PriorShards.build(src, enc, store=store / "b").encode())
    return fit, encode, again


def frames(src, cfg, store: Path, kind: str) -> tuple[float, float, float]:
    """(fit s, encode s, re-encode s) of the flow or image VAE (as ``retrieve`` computes them)."""
    from hsr_curate.latent.vision import FrameFeatures, ImageVAEParams
    from hsr_curate.retrieve.vision_features import get_image_encoder
    from hsr_curate.scale.cameras import camera_spec
    from hsr_curate.scale.engine import LocalEngine
    from hsr_curate.scale.image_jobs import FrameLatentJob
    from hsr_curate.scale.jobs import PriorShards

    camera = camera_spec(src)
    feats = FrameFeatures.from_config(kind, cfg.vision, src.fps)
    params = ImageVAEParams.from_config(feats, cfg)
    a = store / f"{kind}-a"
    enc, fit = _timed(lambda: get_image_encoder(src, camera, feats, params, cfg, LocalEngine(), a))
    job = FrameLatentJob(enc.to_bytes(), camera, feats, str(a))
    _, encode = _timed(lambda: PriorShards.over(src, job, LocalEngine()).encode())
    job_b = FrameLatentJob(enc.to_bytes(), camera, feats, str(store / f"{kind}-b"))
    _, again = _timed(lambda: PriorShards.over(src, job_b, LocalEngine()).encode())
    return fit, encode, again


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from hsr_curate.config import RetrieveConfig
    from hsr_curate.data import open_dataset

    src = open_dataset(_prior(args.prior))
    cfg = RetrieveConfig()
    n = src.num_frames
    cam = src.features[src.image_keys[0]]
    rows = []
    with tempfile.TemporaryDirectory(prefix="feature_cost_") as tmp:
        for name, fn in (
            ("br: behaviour VAE (state, action)", lambda s: behaviour(src, cfg, s)),
            ("flow: OpenCV DIS flow + flow VAE", lambda s: frames(src, cfg, s, "flow")),
            ("strap images: image VAE", lambda s: frames(src, cfg, s, "image")),
        ):
            os.environ["HSR_CURATE_CACHE"] = str(Path(tmp) / name.split(":")[0].replace(" ", "_"))
            store = Path(tmp) / "stores" / name.split(":")[0].replace(" ", "_")
            rows.append((name, *fn(store)))
            shutil.rmtree(store, ignore_errors=True)
    load = os.getloadavg()[0]
    print(
        f"prior {src.root}: {n} frames, camera {src.image_keys[0]} ({cam['dtype']}, {cam['shape'][0]} px); "
        f"torch threads {args.threads}; load average {load:.1f} on {os.cpu_count()} cores"
    )
    head = f"{'features':36} {'fit s':>7} {'encode s':>9} {'total µs/fr':>12} {'vs BR':>6}"
    print(head + f" {'infer µs/fr':>12} {'vs BR':>6}")
    br_total = (rows[0][1] + rows[0][2]) / n
    br_inf = rows[0][3] / n
    for name, fit, encode, again in rows:
        total, inf = (fit + encode) / n, again / n
        print(
            f"{name:36} {fit:7.1f} {encode:9.1f} {total * 1e6:12.0f} {total / br_total:5.2f}x "
            f"{inf * 1e6:12.0f} {inf / br_inf:5.1f}x"
        )


if __name__ == "__main__":
    main()
