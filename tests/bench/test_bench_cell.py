"""One cell of a bench run reproduces exactly in a new process (issue #13, item 6)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

TASK = "white_mug_in_microwave_and_close"


def _weights(run: Path) -> str:
    return hashlib.sha256((run / "model.safetensors").read_bytes()).hexdigest()


def test_one_cell_reproduces_in_a_fresh_process(sim_prior: Path, tmp_path: Path) -> None:
    from hsr_curate.bench.runner import run_bench
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc", "hsr"], "jobs": 2})
    first = run_bench(cfg, tmp_path / "a")
    assert set(first["method"]) == {"bc", "hsr"} and (tmp_path / "a" / "results.md").is_file()
    fresh = tmp_path / "fresh"
    cmd = [sys.executable, "-m", "hsr_curate", "bench", "--preset", "tiny", "--prior", str(sim_prior),
           "--methods", "hsr", "--tasks", TASK, "--seeds", "0", "--out", str(fresh), "--json"]  # fmt: skip
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    again = pd.read_csv(fresh / "results.csv")
    printed = json.loads(done.stdout)
    assert printed["results"][0]["success_rate"] == again["success_rate"].iloc[0]
    assert printed["steps"]["ran"]["train"] == 1 and printed["timings"]["train"] > 0
    a = first[first["method"] == "hsr"].iloc[0]
    assert again["success_rate"].iloc[0] == a["success_rate"]
    run = Path("runs") / "hsr" / TASK / "seed0"
    # not only the rate: the same retrieval, the same weights, the same episode outcomes
    m1 = pd.read_parquet(tmp_path / "a" / "retrieved" / "hsr" / TASK / "manifest.parquet")
    m2 = pd.read_parquet(fresh / "retrieved" / "hsr" / TASK / "manifest.parquet")
    pd.testing.assert_frame_equal(m1, m2)
    assert _weights(tmp_path / "a" / run) == _weights(fresh / run)
    ev1, ev2 = (json.loads((d / run / "eval.json").read_text()) for d in (tmp_path / "a", fresh))
    assert ev1["outcomes"] == ev2["outcomes"] and ev1["progress"] == ev2["progress"]


def test_rerun_reuses_every_cached_step(sim_prior: Path, tmp_path: Path) -> None:
    from hsr_curate.bench.runner import run_bench
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc"]})
    run_bench(cfg, tmp_path)
    key = tmp_path / "runs" / "bc" / TASK / ".seed0.key"
    stamp = key.stat().st_mtime_ns
    run_bench(cfg, tmp_path)
    assert key.stat().st_mtime_ns == stamp  # the cell was not retrained
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert "cells (wall)" not in timings  # nothing left to train or evaluate
    # timings.json is the second run's; the history keeps the first's, and says which steps ran
    history = (tmp_path / "timings-history.jsonl").read_text().splitlines()
    first, second = (json.loads(line) for line in history)
    assert first["ran"] == {"generate": 1, "train": 1, "eval": 1} and first["cached"] == {}
    assert first["seconds"]["train"] > 0 and "cells (wall)" in first["seconds"]
    assert second["ran"] == {} and second["cached"] == {"generate": 1, "train": 1, "eval": 1}
    assert second["seconds"] == timings
