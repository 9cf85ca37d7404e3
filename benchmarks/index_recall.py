"""Flat vs IVF for the language stage's cosine top-k at DROID-sized priors: time and recall.

For each ``--rows`` n: synthetic clustered unit vectors (``--clusters`` centres, Gaussian noise of
norm ``--noise`` around each; a hard case for IVF, whose top-10% tail is spread over many cells),
10 held-out queries, k = min(10% of n, 10 000) like a top-10% language stage, and side by side the
build and search seconds of exact ``IndexFlatIP`` and of :func:`build_index` ``kind="ivf"`` with its
default nlist/nprobe, the IVF recall@k against Flat, and recall@10. ``break-even q`` is how many
queries an IVF index must serve before its build time is paid back. Run::

    OMP_WAIT_POLICY=PASSIVE nice -n 10 .venv/bin/python benchmarks/index_recall.py \\
        --rows 100000 1000000 --dim 384
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hsr_curate.scale.index import build_index, recall_at_k


def clustered_unit(n: int, d: int, clusters: int, noise: float, seed: int) -> np.ndarray:
    """float32 [n, d] unit vectors: a random centre each plus noise of norm ~``noise``."""
    rng = np.random.default_rng(seed)
    cen = rng.standard_normal((clusters, d), dtype=np.float32)
    cen /= np.linalg.norm(cen, axis=1, keepdims=True)
    x = np.empty((n, d), dtype=np.float32)
    for s in range(0, n, 100_000):  # chunks keep the peak at ~1x the output
        e = min(n, s + 100_000)
        x[s:e] = cen[rng.integers(0, clusters, e - s)]
        x[s:e] += rng.standard_normal((e - s, d), dtype=np.float32) * np.float32(noise / np.sqrt(d))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x


def timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--dim", type=int, default=384, help="384 = MiniLM")
    ap.add_argument("--clusters", type=int, default=200)
    ap.add_argument("--noise", type=float, default=1.0)
    ap.add_argument("--queries", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    head = (
        f"{'n':>9} {'d':>4} {'k':>6} | {'flat build':>10} {'flat search':>11} | {'ivf build':>9} "
        f"{'ivf search':>10} {'nlist':>5} {'nprobe':>6} | {'recall@k':>8} {'recall@10':>9} "
        f"{'break-even q':>12}"
    )
    print(head)
    print("-" * len(head))
    for n in a.rows:
        x = clustered_unit(n + a.queries, a.dim, a.clusters, a.noise, a.seed)
        q, x = x[n:], x[:n]
        k = min(n // 10, 10_000)
        flat, fb = timed(build_index, x, "flat")
        (_, exact), fs = timed(flat.search, q, k)
        ivf, ib = timed(build_index, x, "ivf", seed=a.seed)
        (_, approx), is_ = timed(ivf.search, q, k)
        r10 = recall_at_k(ivf.search(q, 10)[1], flat.search(q, 10)[1])
        per_q = (fs - is_) / a.queries
        even = f"{(ib - fb) / per_q:12.0f}" if per_q > 0 else f"{'never':>12}"
        print(
            f"{n:>9} {a.dim:>4} {k:>6} | {fb:>9.2f}s {fs:>10.3f}s | {ib:>8.1f}s {is_:>9.3f}s "
            f"{ivf.nlist:>5} {ivf.nprobe:>6} | {recall_at_k(approx, exact):>8.4f} {r10:>9.4f} {even}",
            flush=True,
        )
        del x, flat, ivf


if __name__ == "__main__":
    main()
