"""Scale-out: encode throughput local vs Ray (1 and 2 workers), peak RSS at 1M / 10M frames, DROID projection.

On one synthetic LeRobot v3 prior (``retrieve_speed.build_prior``: low-dim, 200-frame episodes,
1M-frame files) it times, side by side in one run, the full-prior behaviour encoding
(read shard → VAE → write sharded latents) on

- the ``local`` engine (this process; torch uses both cores),
- the ``ray`` engine with 1 worker and with 2 workers (a local Ray cluster, one thread per worker),

then the distributed rerank top-k (``k`` fixed) from the stored latents on each engine, and checks
the engines' outputs are identical. Peak RSS of a local full pass (encode every shard + top-k, no
store) is measured in a fresh child process per ``--rss-sizes``: it must not grow with the prior.
Finally it prints a projection for DROID (27M frames) on N nodes from the measured per-frame cost
of one Ray worker and the measured 1→2 worker scaling. Run::

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/scale.py --frames 1000000 \
        --rss-sizes 1000000 10000000 --json scale.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from retrieve_speed import build_prior, peak_rss_mib, target_latents_like  # noqa: E402

DROID_FRAMES = 27_000_000
TOP_K = 100_000


def _encoder(root: Path):
    from hsr_curate.data import open_dataset
    from hsr_curate.latent.behavior import VAEParams
    from hsr_curate.retrieve.behavior import get_encoder

    return get_encoder(open_dataset(root), VAEParams(epochs=1, max_train_frames=200_000))


def run_engine(root: Path, engine, store: Path, shard_frames: int, zt: np.ndarray) -> dict:
    from hsr_curate.data import open_dataset
    from hsr_curate.scale.jobs import PriorShards

    src = open_dataset(root)
    plan = PriorShards.build(src, _encoder(root), engine, store, shard_frames)
    t0 = time.perf_counter()
    res = plan.encode()
    t_enc = time.perf_counter() - t0
    assert all(r["computed"] for r in res), "store was not empty"
    t0 = time.perf_counter()
    top = plan.top_k(zt, TOP_K)
    t_top = time.perf_counter() - t0
    return {
        "engine": engine.name,
        "workers": getattr(engine, "workers", None),
        "shards": len(res),
        "encode_s": round(t_enc, 2),
        "encode_frames_per_s": round(src.num_frames / t_enc),
        # steady state inside the workers (excludes Ray start-up and worker imports)
        "in_worker_us_per_frame": round(1e6 * sum(r["seconds"] for r in res) / src.num_frames, 2),
        "topk_s": round(t_top, 2),
        "topk_frames_per_s": round(src.num_frames / t_top),
        "_top": top,
    }


def rss_child(root: str, shard_frames: int) -> None:
    """Local full pass without a store: encode every shard and fold a top-k; prints peak RSS."""
    from hsr_curate.data import open_dataset
    from hsr_curate.scale.engine import LocalEngine
    from hsr_curate.scale.jobs import PriorShards

    src = open_dataset(root)
    enc = _encoder(Path(root))
    zt = target_latents_like(src, enc, np.random.default_rng(0))
    base = peak_rss_mib()
    t0 = time.perf_counter()
    top = PriorShards.build(src, enc, LocalEngine(), None, shard_frames).top_k(zt, TOP_K)
    dt = time.perf_counter() - t0
    out = {
        "frames": top["scored"],
        "peak_rss_mib": round(peak_rss_mib(), 1),
        "rss_before_mib": round(base, 1),
    }
    print(json.dumps({**out, "pass_s": round(dt, 2)}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--rss-sizes", type=int, nargs="*", default=[1_000_000, 10_000_000])
    ap.add_argument("--shard-frames", type=int, default=65536)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "hsr_scale_bench")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--_rss-child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._rss_child:
        rss_child(a._rss_child[0], int(a._rss_child[1]))
        return

    import ray

    from hsr_curate.data import open_dataset
    from hsr_curate.scale.engine import LocalEngine, RayEngine

    a.work.mkdir(parents=True, exist_ok=True)
    root = build_prior(a.work / f"prior_{a.frames}", a.frames)
    src = open_dataset(root)
    zt = target_latents_like(src, _encoder(root), np.random.default_rng(0))
    runs = []
    with tempfile.TemporaryDirectory(dir=a.work) as tmp:
        runs.append(run_engine(root, LocalEngine(), Path(tmp) / "local", a.shard_frames, zt))
        for w in (1, 2):
            ray.init(num_cpus=w, include_dashboard=False, log_to_driver=False)
            try:
                runs.append(run_engine(root, RayEngine(workers=w), Path(tmp) / f"ray{w}", a.shard_frames, zt))
            finally:
                ray.shutdown()
    ref = runs[0].pop("_top")
    for r in runs[1:]:
        top = r.pop("_top")
        r["identical_to_local"] = all(np.array_equal(ref[c], top[c]) for c in ("index", "score"))
    print(f"prior: {src.num_frames} frames, {src.num_episodes} episodes, shards of {a.shard_frames} frames")
    head = f"{'engine':<8}{'workers':>8}{'encode s':>10}{'frames/s':>11}{'us/frame':>10}"
    print(f"{head}{'top-k s':>9}{'frames/s':>11}  equal")
    for r in runs:
        print(
            f"{r['engine']:<8}{r['workers'] or '-':>8}{r['encode_s']:>10}{r['encode_frames_per_s']:>11}"
            f"{r['in_worker_us_per_frame']:>10}{r['topk_s']:>9}{r['topk_frames_per_s']:>11}"
            f"  {r.get('identical_to_local', '(ref)')}"
        )
    r1, r2 = runs[1], runs[2]
    scaling = r2["encode_frames_per_s"] / r1["encode_frames_per_s"]
    vs_local = r2["encode_frames_per_s"] / runs[0]["encode_frames_per_s"]
    print(f"ratios: ray(2)/ray(1) encode {scaling:.2f}x, ray(2)/local {vs_local:.2f}x")
    rss = []
    for n in a.rss_sizes:
        r = build_prior(a.work / f"prior_{n}", n)
        cmd = [sys.executable, __file__, "--_rss-child", str(r), str(a.shard_frames)]
        child = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rss.append(json.loads(child.stdout.strip().splitlines()[-1]))
        m = rss[-1]
        print(f"peak RSS, local full pass over {n} frames: {m['peak_rss_mib']} MiB ({m['pass_s']} s)")
    # projection: one worker's measured in-worker cost per frame, at the measured 2-worker efficiency
    # (capped at 1), plus the measured fixed start-up (wall minus in-worker time of the 1-worker run)
    per_frame = r1["in_worker_us_per_frame"] / 1e6
    startup = max(0.0, r1["encode_s"] - per_frame * src.num_frames)
    eff = min(1.0, scaling / 2)
    proj = []
    for nodes in (1, 4, 16, 64):
        workers = nodes * 16
        hours = (DROID_FRAMES * per_frame / (workers * eff) + startup) / 3600
        proj.append({"nodes": nodes, "workers": workers, "hours": round(hours, 3)})
    print(
        f"DROID projection ({DROID_FRAMES / 1e6:.0f}M frames, 16 workers/node, "
        f"{per_frame * 1e6:.1f} us/frame/worker, parallel efficiency {eff:.2f}, start-up {startup:.0f} s): "
        + ", ".join(f"{p['nodes']} node(s) {p['hours'] * 60:.1f} min" for p in proj)
    )
    if a.json:
        a.json.write_text(json.dumps({"runs": runs, "rss": rss, "projection": proj}, indent=1))


if __name__ == "__main__":
    main()
