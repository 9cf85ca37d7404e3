"""How fast is HSR retrieval on a large prior, and how close to the hardware limits?

Builds a synthetic LeRobot v3 prior of N frames by writing parquet directly (lerobot's
``add_frame`` path would take hours at 1M frames): a 2-episode dataset made by lerobot gives the
exact ``meta/info.json`` / ``tasks.parquet`` layout, then ``data/`` and ``meta/episodes`` are
replaced by N frames of low-dim data (state 8, action 7, no cameras), 200-frame episodes, 90 tasks.
Per-episode stats are real min/max/mean/std; the quantile columns reuse min/mean/max (the writer
only aggregates them). Then it times, on that prior:

- language stage (embedding the prior's distinct instructions + faiss top-M per subtask),
- behaviour encoder training (``--vae-epochs``, default 2, on ≤ 500k sampled frames),
- encoding D_lang's frames, rerank (faiss k=1 search + top-F% + segments),
- writing D_rerank with the writer (+ manifest), printed next to the time to read the same
  frames (every column) straight from the data files (goal: write <= 5x read),

next to the time to merely *read* D_lang's touched frames and the BLAS brute-force limit of the
rerank (one float32 GEMM ‖z‖²+‖t‖²−2zt^T and a row min over the same arrays). Peak RSS of a
streamed full-prior pass (encode every frame via ``iter_lowdim`` + score against the target) is
measured in a child process at each ``--rss-sizes``. Run::

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/retrieve_speed.py --frames 1000000 \
        --rss-sizes 1000000 10000000 --json results.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _read_floor import read_frames

EP_LEN = 200
N_TASKS = 90
OBJECTS = [
    "black bowl",
    "white mug",
    "red mug",
    "alphabet soup",
    "ketchup",
    "butter",
    "pot",
    "plate",
    "basket",
]
VERBS = [
    "put the {o} on the plate",
    "open the top drawer",
    "close the microwave",
    "turn on the stove",
    "push the {o} to the left",
    "pick up the {o} and place it in the basket",
    "turn off the stove",
    "open the microwave",
    "close the bottom drawer",
    "put the {o} in the basket",
]


def task_strings() -> list[str]:
    out = []
    for i in range(N_TASKS):
        t = VERBS[i % len(VERBS)].format(o=OBJECTS[(i // len(VERBS)) % len(OBJECTS)])
        out.append(t if t not in out else f"{t} in scene {i}")
    return out


def build_prior(root: Path, n_frames: int, seed: int = 0, file_frames: int = 1_000_000) -> Path:
    """A LeRobot v3 prior of ``n_frames`` low-dim frames, written with pyarrow (reused if present)."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hsr_curate.data import make_synthetic_dataset

    info_f = root / "meta" / "info.json"
    if (
        info_f.is_file()
        and json.loads(info_f.read_text()).get("total_frames") == (n_frames // EP_LEN) * EP_LEN
    ):
        return root
    make_synthetic_dataset(root, n_episodes=2, length=5, image_shape=None, tasks=task_strings()[:2])
    for f in (root / "data").rglob("*.parquet"):
        f.unlink()
    tasks = task_strings()
    n_eps = n_frames // EP_LEN
    rng = np.random.default_rng(seed)
    proto = rng.normal(size=(N_TASKS, 15)).astype(np.float32)  # each task: its own state-action mean
    ep_task = rng.integers(0, N_TASKS, n_eps)
    ep_rows = []
    for file_i, e0 in enumerate(range(0, n_eps, file_frames // EP_LEN)):
        e1 = min(n_eps, e0 + file_frames // EP_LEN)
        n = (e1 - e0) * EP_LEN
        eps = np.repeat(np.arange(e0, e1), EP_LEN)
        t = np.tile(np.linspace(0, 1, EP_LEN, dtype=np.float32), e1 - e0)[:, None]
        x = proto[ep_task[eps]] * (0.5 + t) + 0.1 * rng.standard_normal((n, 15), dtype=np.float32)
        fr = np.tile(np.arange(EP_LEN), e1 - e0)
        table = pa.table(
            {
                "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(x[:, :8].ravel()), 8),
                "action": pa.FixedSizeListArray.from_arrays(pa.array(x[:, 8:].ravel()), 7),
                "timestamp": pa.array((fr / 20).astype(np.float32)),
                "frame_index": pa.array(fr.astype(np.int64)),
                "episode_index": pa.array(eps.astype(np.int64)),
                "index": pa.array(np.arange(e0 * EP_LEN, e1 * EP_LEN, dtype=np.int64)),
                "task_index": pa.array(ep_task[eps].astype(np.int64)),
            }
        )
        path = root / f"data/chunk-000/file-{file_i:03d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path, row_group_size=EP_LEN)  # one row group per episode, as lerobot writes
        starts = np.arange(0, n, EP_LEN)
        for name, col in (("observation.state", x[:, :8]), ("action", x[:, 8:])):
            stats = {
                "min": np.minimum.reduceat(col, starts),
                "max": np.maximum.reduceat(col, starts),
                "mean": np.add.reduceat(col, starts) / EP_LEN,
            }
            stats["std"] = np.sqrt(
                np.maximum(np.add.reduceat(col**2, starts) / EP_LEN - stats["mean"] ** 2, 0)
            )
            for k, v in stats.items():
                ep_rows.append((file_i, f"stats/{name}/{k}", v))
        ep_rows.append((file_i, "_range", (e0, e1)))
    # meta/episodes: one table for all episodes
    cols: dict[str, list] = {}
    for _fi, key, v in ep_rows:
        if key != "_range":
            cols.setdefault(key, []).append(v)
    meta = pd.DataFrame(
        {
            "episode_index": np.arange(n_eps),
            "tasks": [[tasks[i]] for i in ep_task],
            "length": EP_LEN,
            "data/chunk_index": 0,
            "data/file_index": np.arange(n_eps) // (file_frames // EP_LEN),
            "dataset_from_index": np.arange(n_eps) * EP_LEN,
            "dataset_to_index": (np.arange(n_eps) + 1) * EP_LEN,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
    )
    for key, parts in cols.items():
        arr = np.concatenate(parts).astype(np.float64)
        meta[key] = list(arr)
        if key.endswith("/mean"):
            base = key[: -len("mean")]
            meta[base + "count"] = [np.array([EP_LEN])] * n_eps
            for q, src_key in (
                ("q01", "min"),
                ("q10", "min"),
                ("q50", "mean"),
                ("q90", "max"),
                ("q99", "max"),
            ):
                meta[base + q] = list(np.concatenate(cols[base + src_key]).astype(np.float64))
    for f in (root / "meta/episodes").rglob("*.parquet"):
        f.unlink()
    (root / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    meta.to_parquet(root / "meta/episodes/chunk-000/file-000.parquet", index=False)
    pd.DataFrame({"task_index": np.arange(N_TASKS)}, index=pd.Index(tasks, name="task")).to_parquet(
        root / "meta/tasks.parquet"
    )
    info = json.loads((root / "meta/info.json").read_text())
    info.update(
        total_episodes=n_eps,
        total_frames=n_eps * EP_LEN,
        total_tasks=N_TASKS,
        splits={"train": f"0:{n_eps}"},
        data_files_size_in_mb=10_000,
    )
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    return root


def target_latents_like(src, enc, rng, n_demo: int = 5):
    """Five 'target demos': prior-like episodes of three tasks, perturbed (the target is not in the prior)."""
    from hsr_curate.latent.behavior import behavior_features

    eps = rng.choice(src.num_episodes, n_demo, replace=False).tolist()
    d = src.read_lowdim(("state", "action"), episodes=eps)
    x = behavior_features(d["state"], d["action"]) + 0.05 * rng.standard_normal((len(d["state"]), 15)).astype(
        np.float32
    )
    return enc.transform(x.astype(np.float32))


def peak_rss_mib() -> float:
    """VmHWM of this process (ru_maxrss would carry the parent's peak across fork+exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def rss_child(root: str, enc_dir: str) -> None:
    """Streamed full pass: encode + score every frame; prints peak RSS (MiB)."""
    from hsr_curate.data import open_dataset
    from hsr_curate.latent.behavior import BehaviorEncoder
    from hsr_curate.retrieve.behavior import score_source

    src = open_dataset(root)
    enc = BehaviorEncoder.load(Path(enc_dir))
    zt = target_latents_like(src, enc, np.random.default_rng(0))
    base = peak_rss_mib()
    t0 = time.perf_counter()
    scores, _, _ = score_source(src, enc, zt)
    dt = time.perf_counter() - t0
    peak = peak_rss_mib()
    print(
        json.dumps(
            {
                "frames": len(scores),
                "peak_rss_mib": round(peak, 1),
                "rss_before_pass_mib": round(base, 1),
                "encode_score_s": round(dt, 2),
            }
        )
    )


def rss_runs(work: Path, sizes: list[int], params) -> list[dict]:
    """Peak RSS of a streamed full-prior encode+score pass, one fresh process per prior size."""
    from hsr_curate.data import open_dataset
    from hsr_curate.retrieve.behavior import encoder_dir, get_encoder

    out = []
    for n in sizes:
        r = build_prior(work / f"prior_{n}", n)
        get_encoder(open_dataset(r), params)  # trained (or cached) here, loaded by the child
        d = encoder_dir(open_dataset(r), params)
        cmd = [sys.executable, __file__, "--_rss-child", str(r), str(d)]
        child = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out.append(json.loads(child.stdout.strip().splitlines()[-1]))
    return out


def timed(fn, *a, **k):
    t0 = time.perf_counter()
    r = fn(*a, **k)
    return r, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--rss-sizes", type=int, nargs="*", default=[1_000_000, 10_000_000])
    ap.add_argument("--vae-epochs", type=int, default=2)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--rss-only", action="store_true", help="Only the peak-RSS passes.")
    ap.add_argument("--_rss-child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._rss_child:
        return rss_child(*args._rss_child)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    work = args.workdir or Path(tempfile.mkdtemp(prefix="hsr_retrieve_bench_"))
    os.environ.setdefault("HSR_CURATE_CACHE", str(work / "cache"))

    from hsr_curate.data import open_dataset
    from hsr_curate.data.manifest import write_manifest
    from hsr_curate.data.writer import write_segments
    from hsr_curate.latent.behavior import VAEParams, nearest_target_score
    from hsr_curate.retrieve.behavior import encode_source, get_encoder
    from hsr_curate.retrieve.frames import frame_rows, keep_count, top_k
    from hsr_curate.retrieve.language import language_stage
    from hsr_curate.text import get_embedder

    res: dict = {"frames": args.frames, "episode_length": EP_LEN, "tasks": N_TASKS, "threads": os.cpu_count()}
    params = VAEParams(epochs=args.vae_epochs)
    if args.rss_only:
        res["rss"] = rss_runs(work, args.rss_sizes, params)
        print(json.dumps(res, indent=2))
        return
    root, res["build_prior_s"] = timed(build_prior, work / f"prior_{args.frames}", args.frames)
    src = open_dataset(root)
    emb = get_embedder()
    emb.embed(["warm up"])
    subtasks = ["open the top drawer", "put the black bowl on the plate", "turn on the stove"]
    (lang, _), res["language_s"] = timed(language_stage, src.episodes, subtasks, 0.10, emb)
    res["d_lang_episodes"] = len(lang)
    enc, res["vae_train_s"] = timed(get_encoder, src, params)
    res["vae_train_frames"] = min(params.max_train_frames, args.frames)
    rng = np.random.default_rng(1)
    zt = target_latents_like(src, enc, rng)
    res["target_frames"] = len(zt)
    eps = lang["episode_index"].tolist()
    _, res["read_touched_s"] = timed(src.read_lowdim, ("state", "action"), eps)
    lat, res["encode_d_lang_s"] = timed(encode_source, src, enc, eps)
    res["d_lang_frames"] = len(lat)

    def rerank():
        s = nearest_target_score(lat.z, zt)
        keep = top_k(s, keep_count(0.30, len(lat)))
        return frame_rows(lat.episode_index[keep], lat.frame_index[keep], s[keep], "rerank")

    rows, res["rerank_s"] = timed(rerank)

    def blas_limit():
        z = lat.z
        d = (z * z).sum(1)[:, None] + (zt * zt).sum(1)[None] - 2.0 * (z @ zt.T)
        return d.min(1)

    _, res["rerank_blas_bruteforce_s"] = timed(blas_limit)
    _, res["rerank_gemm_only_s"] = timed(lambda: lat.z @ zt.T)
    res["rerank_gflop"] = round(2 * len(lat) * len(zt) * lat.z.shape[1] / 1e9, 2)
    res["d_rerank_frames"] = int((rows.to_frame - rows.from_frame).sum())
    res["d_rerank_segments"] = len(rows)
    from hsr_curate.data import Segment

    segs = [
        Segment(int(a), int(b), int(c))
        for a, b, c in rows[["episode_index", "from_frame", "to_frame"]].itertuples(index=False)
    ]
    out = work / "out"
    _, res["read_d_rerank_frames_s"] = timed(read_frames, src, segs)
    _, res["write_d_rerank_s"] = timed(write_segments, src, sorted(segs), out / "d_rerank", overwrite=True)
    res["write_over_read"] = round(res["write_d_rerank_s"] / res["read_d_rerank_frames_s"], 2)
    rows["source"] = src.repo_id
    _, res["write_manifest_s"] = timed(write_manifest, out, rows, {"method": "hsr"})

    res["rss"] = rss_runs(work, args.rss_sizes, params)
    text = json.dumps(res, indent=2)
    print(text)
    print(
        f"\nD_rerank: {res['d_rerank_frames']} frames in {res['d_rerank_segments']} segments | "
        f"read them (every column): {res['read_d_rerank_frames_s']:.2f} s | "
        f"write them as a LeRobot dataset: {res['write_d_rerank_s']:.2f} s | "
        f"write / read = {res['write_over_read']:.1f}x (goal <= 5x)"
    )
    if args.json:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
