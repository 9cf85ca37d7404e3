"""A small retrieval output (OUT_DIR) in the documented shape, built from a real synthetic prior.

Shared by tests/publish and tests/export (loaded by path from their conftests): a LeRobot prior
from ``make_synthetic_dataset``, ``d_lang/`` (whole episodes) and ``d_rerank/`` (frame ranges) written
by the data writer, ``manifest.parquet`` via ``write_manifest``, a ``PLAN.json`` and a
``retrieval.json`` with the fields ``hsr_curate.retrieve.outputs.summary`` writes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

PRIOR_TASKS = ("pick up the red block", "open the drawer", "turn on the stove")
TARGET_TASK = "open the drawer and pick up the red block"
EPISODES, LENGTH = 6, 20
LANG_EPISODES = [0, 1, 3, 4]
# (episode, from, to, subtask, weight): episode 0/3 are "pick", 1/4 "open the drawer"
RERANK = [
    (0, 2, 12, "pick up the red block", 1.0),
    (1, 0, 8, "open the drawer", 2.0),
    (3, 5, 20, "pick up the red block", 0.5),
]
PLAN = {
    "chosen": {
        "subtasks": [
            {
                "instruction": "open the drawer",
                "skill_index": 1,
                "skill_similarity": 0.91,
                "confidence": 0.74,
            },
            {
                "instruction": "pick up the red block",
                "skill_index": 0,
                "skill_similarity": 0.88,
                "confidence": 0.62,
            },
        ],
        "semantic_score": 0.9,
        "score": 0.7,
    },
    "candidates": [],
    "planner": "rules",
}


def build_retrieval_out(root: Path) -> dict[str, Path]:
    from hsr_curate.data import Segment, make_synthetic_dataset, open_dataset, write_episodes, write_segments
    from hsr_curate.data.manifest import write_manifest

    root.mkdir(parents=True, exist_ok=True)
    prior_root = make_synthetic_dataset(
        root / "prior",
        n_episodes=EPISODES,
        length=LENGTH,
        tasks=PRIOR_TASKS,
        image_shape=(16, 16, 3),
        repo_id="local/prior",
    )
    prior = open_dataset(prior_root)
    out = root / "out"
    out.mkdir()
    write_episodes(prior, LANG_EPISODES, out / "d_lang", repo_id="local/prior_hsr_d_lang")
    write_segments(
        prior,
        [Segment(e, a, b) for e, a, b, _, _ in RERANK],
        out / "d_rerank",
        repo_id="local/prior_hsr_d_rerank",
    )
    for d in ("d_lang", "d_rerank"):
        (out / d / "README.md").write_text(f"---\nlicense: other\n---\n# retrieve's own card for {d}\n")
    task_of = {e: PRIOR_TASKS[e % len(PRIOR_TASKS)] for e in range(EPISODES)}
    rows = [
        {
            "episode_index": e,
            "from_frame": 0,
            "to_frame": LENGTH,
            "stage": "lang",
            "subtask": task_of[e],
            "score": 0.8,
            "weight": 1.0,
            "task": task_of[e],
        }
        for e in LANG_EPISODES
    ] + [
        {
            "episode_index": e,
            "from_frame": a,
            "to_frame": b,
            "stage": "rerank",
            "subtask": s,
            "score": 0.5,
            "weight": w,
            "task": task_of[e],
        }
        for e, a, b, s, w in RERANK
    ]
    df = pd.DataFrame(rows)
    df["source"] = "local/prior"
    df["source_revision"] = "v3.0"
    plan_path = root / "PLAN.json"
    plan_path.write_text(json.dumps(PLAN))
    rr_frames = sum(b - a for _, a, b, _, _ in RERANK)
    summary = {
        "schema_version": 1,
        "method": "hsr",
        "created": "2026-12-14T12:00:00+00:00",
        "version": "0.1.0",
        "prior": {
            "root": str(prior_root),
            "repo_id": "local/prior",
            "revision": "v3.0",
            "episodes": EPISODES,
            "frames": EPISODES * LENGTH,
            "fps": 20,
        },
        "target": {
            "root": str(root / "target"),
            "repo_id": "local/target",
            "task": TARGET_TASK,
            "episodes": [0, 1, 2, 3, 4],
            "frames": 100,
        },
        "plan": {
            "path": str(plan_path),
            "subtasks": [s["instruction"] for s in PLAN["chosen"]["subtasks"]],
            "used": True,
        },
        "parameters": {
            "method": "hsr",
            "top_episodes": 0.1,
            "keep_frames": 0.3,
            "seed": 0,
            "embedder": {"model": None, "batch_size": 256},
        },
        "stages": {
            "lang": {
                "segments": 4,
                "episodes": 4,
                "frames": 4 * LENGTH,
                "prior_fraction": 4 / EPISODES,
                "dir": "d_lang",
                "per_subtask": [],
                "histogram": [],
            },
            "rerank": {
                "segments": 3,
                "episodes": 3,
                "frames": rr_frames,
                "prior_fraction": rr_frames / (EPISODES * LENGTH),
                "dir": "d_rerank",
                "per_subtask": [
                    {"subtask": 0, "instruction": "open the drawer", "rows": 1, "frames": 8},
                    {"subtask": 1, "instruction": "pick up the red block", "rows": 2, "frames": 25},
                ],
                "histogram": [],
            },
        },
        "final_stage": "rerank",
        "method_stats": {},
        "queries": [s["instruction"] for s in PLAN["chosen"]["subtasks"]],
    }
    write_manifest(out, df, {"method": "hsr"})
    (out / "retrieval.json").write_text(json.dumps(summary, indent=2))
    return {"root": root, "prior": prior_root, "out": out, "plan": plan_path}


def snapshot(path: Path) -> dict[str, tuple[int, int]]:
    """(size, mtime_ns) of every file under ``path``: to prove a command changed nothing."""
    return {
        str(p.relative_to(path)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in path.rglob("*")
        if p.is_file()
    }


_SHARED: dict[str, Path] = {}


def shared_out(tmp_path_factory) -> dict[str, Path]:
    """Build once per pytest session, whichever test directory asks first (tests only read it)."""
    if not _SHARED:
        _SHARED.update(build_retrieval_out(tmp_path_factory.mktemp("retrieval_out")))
    return _SHARED
