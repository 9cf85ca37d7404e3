"""``info`` and ``cluster`` at DROID's metadata scale: 92k episodes, ~50k distinct instructions.

Builds a synthetic prior shaped like lerobot's DROID 1.0.1 port the way ``retrieve_speed.py``
builds its priors: a 2-episode dataset written by lerobot (the port's instruction, success, state
and action features; no cameras, which neither verb reads) gives the exact ``meta/info.json``, then
``data/`` and ``meta/episodes`` are replaced by pyarrow-written tables: ``--episodes`` episodes of
``--rss-frames`` frames, 1,000 episodes per data file and one row group per episode as lerobot
writes them, three
``language_instruction*`` string columns drawn from ``--instructions`` distinct strings (every
episode has one, half a second, a quarter a third), ``--empty`` of the episodes without any
instruction and ``--failed`` with ``is_episode_successful`` false (DROID 1.0.1: 92,233 episodes,
~17 % not successful).

Each verb runs in a fresh child process (peak RSS = that process's VmHWM) and prints the time of
each step: opening (includes importing lerobot), reading the labels (variants + success, columnar,
dictionary-encoded, from each episode's first row; ``info`` scans, ``cluster`` then reads the
cached scan), the mapping check, and clustering. Embedding
~50k strings with MiniLM takes minutes on 2 loaded cores, so by default the cluster child uses a
deterministic stand-in embedder (timed separately and subtracted) and the real embedding time is
**estimated** from a measured sample (``--embed-sample`` strings, the cluster's own batch size):
the printout marks it ``est.``. ``--embed-all`` embeds every string for real instead.

Peak RSS is measured at each ``--rss-frames`` (frames per episode) to show that memory does not
grow with the number of frames. Run::

    OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/droid_metadata.py \
        [--episodes 92233] [--instructions 50000] [--rss-frames 8 32] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).parent))

from cluster_speed import StandInEmbedder, synthetic_instructions  # noqa: E402
from retrieve_speed import peak_rss_mib  # noqa: E402

LABEL_FEATURES = {
    "language_instruction": {"dtype": "string", "shape": (1,), "names": None},
    "language_instruction_2": {"dtype": "string", "shape": (1,), "names": None},
    "language_instruction_3": {"dtype": "string", "shape": (1,), "names": None},
    "is_episode_successful": {"dtype": "bool", "shape": (1,), "names": None},
    "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
    "action": {"dtype": "float32", "shape": (8,), "names": None},
}
#: episodes per data file: lerobot cuts data files at ~100 MB (``data_files_size_in_mb``), about a
#: thousand DROID episodes of low-dim + label columns; one row group per episode inside
EPISODES_PER_FILE = 1000


def build_prior(root: Path, episodes: int, instructions: int, fpe: int, empty: float, failed: float) -> Path:
    """A DROID-shaped prior (metadata + label/low-dim columns) at ``root``; reused if present."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info_f = root / "meta" / "info.json"
    files = -(-episodes // EPISODES_PER_FILE)
    if (
        info_f.is_file()
        and json.loads(info_f.read_text()).get("total_frames") == episodes * fpe
        and len(list((root / "data").rglob("*.parquet"))) == files
    ):
        return root
    ds = LeRobotDataset.create(
        "local/droid_meta", fps=15, features=LABEL_FEATURES, root=root, use_videos=False
    )
    zeros = np.zeros(8, np.float32)
    for e in range(2):
        for _ in range(2):
            frame = {k: "" for k in LABEL_FEATURES if k.startswith("language")}
            frame.update({"is_episode_successful": np.array([True]), "task": f"x{e}"})
            ds.add_frame({**frame, "observation.state": zeros, "action": zeros})
        ds.save_episode()
    ds.finalize()
    for f in [*(root / "data").rglob("*.parquet"), *(root / "meta/episodes").rglob("*.parquet")]:
        f.unlink()
    rng = np.random.default_rng(0)
    pool = np.array([""] + synthetic_instructions(instructions), dtype=object)  # 0 = no text
    first = 1 + rng.permutation(episodes) % instructions  # every string is some episode's first
    second = np.where(rng.random(episodes) < 0.5, rng.integers(1, instructions + 1, episodes), 0)
    third = np.where(rng.random(episodes) < 0.25, rng.integers(1, instructions + 1, episodes), 0)
    none = rng.random(episodes) < empty
    first[none], second[none], third[none] = 0, 0, 0
    ok = rng.random(episodes) >= failed
    per_file = EPISODES_PER_FILE
    for fi, e0 in enumerate(range(0, episodes, per_file)):
        e1 = min(episodes, e0 + per_file)
        eps = np.repeat(np.arange(e0, e1), fpe)
        fr = np.tile(np.arange(fpe), e1 - e0)
        x = rng.standard_normal((len(eps), 16), dtype=np.float32)
        cols = {
            "language_instruction": pa.array(pool[first[eps]].tolist(), pa.string()),
            "language_instruction_2": pa.array(pool[second[eps]].tolist(), pa.string()),
            "language_instruction_3": pa.array(pool[third[eps]].tolist(), pa.string()),
            "is_episode_successful": pa.array(ok[eps]),
            "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(x[:, :8].ravel()), 8),
            "action": pa.FixedSizeListArray.from_arrays(pa.array(x[:, 8:].ravel()), 8),
            "timestamp": pa.array((fr / 15).astype(np.float32)),
            "frame_index": pa.array(fr.astype(np.int64)),
            "episode_index": pa.array(eps.astype(np.int64)),
            "index": pa.array((eps * fpe + fr).astype(np.int64)),
            "task_index": pa.array(first[eps].astype(np.int64)),
        }
        path = root / f"data/chunk-000/file-{fi:03d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(cols), path, row_group_size=fpe)  # one row group per episode
    idx = np.arange(episodes)
    meta = pd.DataFrame(
        {
            "episode_index": idx,
            "tasks": [[t] for t in pool[first]],
            "length": fpe,
            "data/chunk_index": 0,
            "data/file_index": idx // per_file,
            "dataset_from_index": idx * fpe,
            "dataset_to_index": (idx + 1) * fpe,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
    )
    (root / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    meta.to_parquet(root / "meta/episodes/chunk-000/file-000.parquet", index=False)
    tasks = pd.DataFrame(
        {"task_index": np.arange(instructions + 1)}, index=pd.Index(pool.tolist(), name="task")
    )
    tasks.to_parquet(root / "meta/tasks.parquet")
    info = json.loads(info_f.read_text())
    info.update(total_episodes=episodes, total_frames=episodes * fpe, total_tasks=instructions + 1,
                splits={"train": f"0:{episodes}"})  # fmt: skip
    info_f.write_text(json.dumps(info, indent=4))
    return root


class TimedEmbedder:
    """Wraps an embedder; counts the distinct strings asked for and the seconds spent inside."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.seconds, self.strings = inner, getattr(inner, "name", "?"), 0.0, 0

    def embed(self, texts, show_progress: bool = False):
        t0 = time.perf_counter()
        out = self.inner.embed(list(texts))
        self.seconds += time.perf_counter() - t0
        self.strings += len(set(texts))
        return out


def child_info(root: str) -> dict:
    import contextlib
    import io

    from hsr_curate.cli import main

    out = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out):
        try:
            main(["info", root, "--mapping", "droid", "--json"])
        except SystemExit as e:
            if e.code:
                raise
    wall = time.perf_counter() - t0
    d = json.loads(out.getvalue())
    return {
        "timing_s": d["timing_s"],
        "wall_s": round(wall, 2),
        "labels": d["labels"],
        "peak_rss_mib": peak_rss_mib(),
    }


def child_cluster(root: str, out: str, real: bool) -> dict:
    import torch

    from hsr_curate.config import ClusterConfig
    from hsr_curate.skills.stage import run_cluster

    torch.set_num_threads(2)
    emb = TimedEmbedder(None)
    if real:
        from hsr_curate.scale.jobs import ShardedEmbedder

        emb.inner = ShardedEmbedder(None, cache_dir=Path(out).parent / "emb-cache")
    else:
        emb.inner = StandInEmbedder()
    timings: dict = {}
    t0 = time.perf_counter()
    s = run_cluster(root, out, ClusterConfig(k=10, restarts=3), overwrite=True, mapping="droid",
                    timings=timings, embedder=emb)  # fmt: skip
    wall = time.perf_counter() - t0
    return {
        "timing_s": timings, "wall_s": round(wall, 2), "embed_s": round(emb.seconds, 2),
        "embedded_strings": emb.strings, "real_embedder": real, "n_instructions": s.n_instructions,
        "episodes": s.episodes, "peak_rss_mib": peak_rss_mib(),
    }  # fmt: skip


def embed_rate(strings: list[str], batch: int = 256) -> float:
    """MiniLM strings/s on this machine, measured on ``strings`` (2 torch threads)."""
    import torch

    from hsr_curate.text import TextEmbedder

    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as d:
        emb = TextEmbedder(cache_dir=d)
        emb.model.encode(["warm up", "the model"])
        t0 = time.perf_counter()
        emb.model.encode(strings, batch_size=batch, normalize_embeddings=True)
        return len(strings) / (time.perf_counter() - t0)


def run_child(*args: str) -> dict:
    r = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"child {args[:2]} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=92_233)
    ap.add_argument("--instructions", type=int, default=50_000)
    ap.add_argument("--empty", type=float, default=0.015)
    ap.add_argument("--failed", type=float, default=0.17)
    ap.add_argument("--rss-frames", type=int, nargs="+", default=[8, 32], help="Frames per episode.")
    ap.add_argument("--embed-sample", type=int, default=2000)
    ap.add_argument("--embed-all", action="store_true", help="Embed every string for real (minutes).")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--_child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._child:
        kind, *rest = args._child
        res = child_info(*rest) if kind == "info" else child_cluster(rest[0], rest[1], rest[2] == "1")
        print(json.dumps(res))
        return
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    work = args.workdir or Path(tempfile.mkdtemp(prefix="hsr_droid_meta_"))
    os.environ.setdefault("HSR_CURATE_CACHE", str(work / "cache"))
    res: dict = {"episodes": args.episodes, "instructions": args.instructions, "runs": []}
    for fpe in args.rss_frames:
        t0 = time.perf_counter()
        root = build_prior(
            work / f"prior_{fpe}", args.episodes, args.instructions, fpe, args.empty, args.failed
        )
        build_s = time.perf_counter() - t0
        real = args.embed_all and fpe == args.rss_frames[0]
        info = run_child("--_child", "info", str(root))
        cl = run_child("--_child", "cluster", str(root), str(work / f"skills_{fpe}"), "1" if real else "0")
        run = {"frames_per_episode": fpe, "frames": args.episodes * fpe, "build_s": round(build_s, 1)}
        res["runs"].append({**run, "info": info, "cluster": cl})
    first = res["runs"][0]["cluster"]
    sample = synthetic_instructions(args.instructions)[: args.embed_sample]
    from hsr_curate.skills.parse import action_text

    sample = sample + [action_text(t) for t in sample]  # the skill features embed both
    rate = embed_rate(sample)
    res["embed_rate_strings_per_s"] = round(rate, 1)
    res["embed_estimate_s"] = round(first["embedded_strings"] / rate, 1)
    _print(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


def _print(res: dict) -> None:
    print(f"\nDROID-scale metadata: {res['episodes']} episodes, {res['instructions']} distinct instructions "
          f"(loaded machine: {os.getloadavg()[0]:.1f} load on {os.cpu_count()} cores)")  # fmt: skip
    print(f"{'frames':>10} {'step':<34} {'seconds':>9} {'peak RSS MiB':>13}")
    for r in res["runs"]:
        i, c = r["info"], r["cluster"]
        f = f"{r['frames']:>10}"
        print(f"{f} {'build prior (not timed as a step)':<34} {r['build_s']:>9.1f}")
        print(f"{f} {'info: open (incl. lerobot import)':<34} {i['timing_s']['open_s']:>9.2f}")
        labels_s, rss = i["timing_s"]["labels_s"], i["peak_rss_mib"]
        print(f"{f} {'info: labels (scan) + mapping check':<34} {labels_s:>9.2f} {rss:>13.0f}")
        t = c["timing_s"]
        print(f"{f} {'cluster: open':<34} {t['open_s']:>9.2f}")
        print(f"{f} {'cluster: read labels (cached scan)':<34} {t['read_labels_s']:>9.2f}")
        excl = t["cluster_s"] - (0 if c["real_embedder"] else c["embed_s"])
        what = "embedding (real)" if c["real_embedder"] else "(stand-in embedder, subtracted)"
        print(f"{f} {'cluster: featurise + K-means':<34} {excl:>9.2f}   {what}")
        print(f"{f} {'cluster: write':<34} {t['write_s']:>9.2f} {c['peak_rss_mib']:>13.0f}")
    c = res["runs"][0]["cluster"]
    est = res["embed_estimate_s"]
    real = f"; measured for real: {c['embed_s']:.0f} s" if c["real_embedder"] else ""
    print(f"embedding: {c['embedded_strings']} distinct strings (instructions + action texts); MiniLM "
          f"{res['embed_rate_strings_per_s']:.0f} strings/s measured on a sample → est. {est:.0f} s "
          f"({est / 60:.1f} min) on this machine{real}")  # fmt: skip


if __name__ == "__main__":
    main()
