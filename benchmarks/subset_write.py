"""Episode-subset write: hsr-curate ``write_episodes`` vs lerobot ``delete_episodes``, same run.

    .venv/bin/python benchmarks/subset_write.py [--frames 100000] [--keep 0.3] [--work DIR]

Builds a ~100k-frame LeRobot v3 dataset once (cached in ``--work``): lerobot itself records
``--seed-episodes`` episodes (``make_synthetic_dataset``, 32x32 PNG camera), then the data
parquet rows and ``meta/episodes`` rows are replicated with renumbered ``episode_index`` /
``index`` into 20k-frame shards, one row group per episode as lerobot writes them (recording 100k
frames through ``add_frame`` would take minutes and measure nothing of interest). Then it writes
the same random ``--keep`` fraction of episodes with both tools, each in its own subprocess, and
(hsr-curate only: lerobot has no frame-range tool) ``--segments`` random frame ranges, next to the
time to merely read those frames (every column) with pyarrow; it prints
throughput (frames written per second of the write call, dataset opening included) and the
peak RSS of each subprocess (``getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a wrapper that runs only
that subprocess). The two episode-subset outputs are checked to hold the same frames and stats.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from _read_floor import read_frames

ENV = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "HF_HUB_OFFLINE": "1", "SVT_LOG": "1"}
SHARD_FRAMES = 20_000


def build(root: Path, frames: int, seed_episodes: int, length: int) -> Path:
    """A ``frames``-frame dataset made by replicating a small lerobot-recorded one (see module doc)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.io_utils import load_info, write_info

    from hsr_curate.data import make_synthetic_dataset

    if (root / "meta" / "info.json").exists():
        return root
    seed = root.parent / f"{root.name}.seed"
    shutil.rmtree(seed, ignore_errors=True)
    make_synthetic_dataset(seed, n_episodes=seed_episodes, length=length, image_shape=(32, 32, 3))
    tmp = root.parent / f"{root.name}.building"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(seed / "meta", tmp / "meta", ignore=shutil.ignore_patterns("episodes"))
    data = pq.read_table(next((seed / "data").rglob("*.parquet")))
    eps = pq.read_table(next((seed / "meta" / "episodes").rglob("*.parquet")))
    n0, reps = data.num_rows, max(1, frames // data.num_rows)
    per_shard = max(1, SHARD_FRAMES // n0)

    def col(t: pa.Table, name: str, values) -> pa.Table:
        return t.set_column(t.schema.get_field_index(name), name, pa.array(values, t.schema.field(name).type))

    ep_tables, writer, file_idx = [], None, -1
    for r in range(reps):
        if r % per_shard == 0:
            if writer:
                writer.close()
            file_idx += 1
            path = tmp / "data" / "chunk-000" / f"file-{file_idx:03d}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = pq.ParquetWriter(path, data.schema, compression="snappy", use_dictionary=True)
        t = col(data, "episode_index", data.column("episode_index").to_numpy() + r * seed_episodes)
        t = col(t, "index", np.arange(r * n0, (r + 1) * n0))
        ep_col = t.column("episode_index").to_numpy()
        for e in np.unique(ep_col):
            writer.write_table(t.filter(pa.array(ep_col == e)))
        m = col(eps, "episode_index", eps.column("episode_index").to_numpy() + r * seed_episodes)
        for name in ("dataset_from_index", "dataset_to_index"):
            m = col(m, name, eps.column(name).to_numpy() + r * n0)
        m = col(m, "data/file_index", np.full(len(eps), file_idx))
        ep_tables.append(m)
    writer.close()
    (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.concat_tables(ep_tables), tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    info = load_info(tmp)
    info.total_episodes, info.total_frames = reps * seed_episodes, reps * n0
    info.splits = {"train": f"0:{info.total_episodes}"}
    write_info(info, tmp)
    tmp.rename(root)
    shutil.rmtree(seed)
    return root


def child(tool: str, root: Path, out: Path, sel: dict) -> None:
    """Runs in a subprocess: one write, timed; prints JSON."""
    t0 = time.perf_counter()
    if tool.startswith("hsr") or tool == "read-segments":
        import lerobot.datasets.compute_stats
        import lerobot.datasets.dataset_metadata
        import lerobot.datasets.io_utils  # noqa: F401 - import cost is not write throughput

        from hsr_curate.data import Segment, open_dataset, write_episodes, write_segments

        t1 = time.perf_counter()
        src = open_dataset(root)
        t_open = time.perf_counter()
        if tool == "hsr-segments":
            write_segments(src, [Segment(*s) for s in sel["segments"]], out)
        elif tool == "read-segments":
            read_frames(src, [Segment(*s) for s in sel["segments"]])
        else:
            write_episodes(src, sel["episodes"], out)
    else:
        from lerobot.datasets.dataset_tools import delete_episodes
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        t1 = time.perf_counter()
        ds = LeRobotDataset("bench/src", root=root)
        t_open = time.perf_counter()
        drop = sorted(set(range(ds.meta.total_episodes)) - set(sel["episodes"]))
        delete_episodes(ds, drop, output_dir=out, repo_id="bench/lerobot")
    t2 = time.perf_counter()
    print(json.dumps({"import_s": t1 - t0, "open_s": t_open - t1, "write_s": t2 - t1}))


def run_measured(tool: str, root: Path, out: Path, keep_file: Path) -> dict:
    """The child inside a wrapper whose only child it is, so RUSAGE_CHILDREN is that child's."""
    cmd = [
        sys.executable,
        __file__,
        "--child",
        tool,
        "--root",
        str(root),
        "--out",
        str(out),
        "--keep-file",
        str(keep_file),
    ]
    wrapper = (
        "import resource, subprocess, sys, json\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "sys.stderr.write(p.stderr[-3000:] if p.returncode else '')\n"
        "r = json.loads(p.stdout.strip().splitlines()[-1]) if p.returncode == 0 else {'rc': p.returncode}\n"
        "r['peak_rss_mb'] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
        "print(json.dumps(r))"
    )
    p = subprocess.run([sys.executable, "-c", wrapper, *cmd], capture_output=True, text=True, env=ENV)
    sys.stderr.write(p.stderr)
    return json.loads(p.stdout.strip().splitlines()[-1])


def same_frames(a: Path, b: Path) -> bool:
    import numpy as np
    import pyarrow.parquet as pq

    def load(root: Path):
        t = pq.read_table(
            sorted((root / "data").rglob("*.parquet")), columns=["index", "episode_index", "action"]
        )
        t = t.sort_by("index")
        return t.column("episode_index").to_numpy(), np.stack(
            t.column("action").to_numpy(zero_copy_only=False)
        )

    (ea, xa), (eb, xb) = load(a), load(b)
    return bool(np.array_equal(ea, eb) and np.array_equal(xa, xb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--seed-episodes", type=int, default=10)
    ap.add_argument("--length", type=int, default=200)
    ap.add_argument("--keep", type=float, default=0.3, help="fraction of episodes in the subset")
    ap.add_argument("--work", type=Path, default=Path("/tmp/hsr-bench-subset"))
    ap.add_argument("--child"), ap.add_argument("--root", type=Path), ap.add_argument("--out", type=Path)
    ap.add_argument("--segments", type=int, default=2000, help="frame-range segments for write_segments")
    ap.add_argument("--segment-length", type=int, default=15)
    ap.add_argument("--keep-file", type=Path)
    a = ap.parse_args()
    if a.child:
        return child(a.child, a.root, a.out, json.loads(a.keep_file.read_text()))

    import numpy as np

    a.work.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    root = build(a.work / f"src-{a.frames}", a.frames, a.seed_episodes, a.length)
    info = json.loads((root / "meta" / "info.json").read_text())
    print(f"dataset: {info['total_frames']} frames, {info['total_episodes']} episodes", end=" ")
    print(f"(built or found in {time.perf_counter() - t:.1f} s)")
    # Warm the HF datasets arrow cache of meta/ and data/ once, so neither tool pays for it below.
    warm = "import sys\nfrom lerobot.datasets.lerobot_dataset import LeRobotDataset\n"
    warm += "LeRobotDataset('bench/src', root=sys.argv[1])"
    subprocess.run([sys.executable, "-c", warm, str(root)], env=ENV, check=True, capture_output=True)
    rng = np.random.default_rng(0)
    n_ep = info["total_episodes"]
    keep = sorted(rng.choice(n_ep, size=max(1, round(a.keep * n_ep)), replace=False).tolist())
    starts = rng.integers(0, a.length - a.segment_length + 1, a.segments)
    segs = [
        [int(e), int(s), int(s) + a.segment_length]
        for e, s in zip(rng.integers(0, n_ep, a.segments), starts, strict=True)
    ]
    keep_file = a.work / "selection.json"
    keep_file.write_text(json.dumps({"episodes": keep, "segments": segs}))
    frames = {"hsr": len(keep) * a.length, "lerobot": len(keep) * a.length}
    frames["hsr-segments"] = frames["read-segments"] = a.segments * a.segment_length
    res = {}
    for tool in ("hsr", "lerobot", "hsr-segments", "read-segments"):
        out = a.work / f"out-{tool}"
        shutil.rmtree(out, ignore_errors=True)
        res[tool] = run_measured(tool, root, out, keep_file)
    ok = same_frames(a.work / "out-hsr", a.work / "out-lerobot")
    st = [json.loads((a.work / f"out-{t}" / "meta" / "stats.json").read_text()) for t in ("hsr", "lerobot")]
    dstat = max(
        float(np.max(np.abs(np.subtract(st[0][k][s], st[1][k][s]))))
        for k in ("action", "observation.state", "observation.images.image")
        for s in ("min", "max", "mean", "std")
    )
    print(f"\nepisode subset: {len(keep)} of {n_ep} episodes, {frames['hsr']} frames")
    print(f"  outputs hold the same frames: {ok}; max |stats diff| (state/action/image): {dstat:.2e}")
    print(f"segment subset: {a.segments} segments x {a.segment_length} frames (no lerobot counterpart)")
    print(f"{'tool':<34}{'frames':>8}{'open s':>8}{'open+write s':>14}{'frames/s':>11}{'peak RSS MB':>13}")
    names = {
        "hsr": "hsr-curate write_episodes",
        "lerobot": "lerobot delete_episodes",
        "hsr-segments": "hsr-curate write_segments",
        "read-segments": "read the same frames (pyarrow)",
    }
    for tool, name in names.items():
        r = res[tool]
        print(
            f"{name:<34}{frames[tool]:>8}{r['open_s']:>8.2f}{r['write_s']:>14.2f}"
            f"{frames[tool] / r['write_s']:>11.0f}{r['peak_rss_mb']:>13.0f}"
        )
    ratio = res["lerobot"]["write_s"] / res["hsr"]["write_s"]
    print(f"throughput ratio hsr/lerobot (episode subset): {ratio:.2f}x")
    seg_ratio = res["hsr-segments"]["write_s"] / res["read-segments"]["write_s"]
    print(f"segment subset: write / read of the same frames = {seg_ratio:.2f}x (goal <= 5x)")


if __name__ == "__main__":
    main()
