"""``encode --features``: every prior frame's behaviour latent, sharded, resumable, on any engine."""

from __future__ import annotations

import time
from pathlib import Path

from hsr_curate.config import EngineConfig
from hsr_curate.scale.engine import engine_from
from hsr_curate.scale.jobs import PriorShards, default_store
from hsr_curate.scale.store import ShardStore


def encode_prior(src, encoder, cfg: EngineConfig) -> dict:
    """Encode all shards into ``cfg.features`` (skipping finished ones) and write its manifest.

    Returns counts (``computed`` / ``reused`` shards) and the throughput of this run.
    """
    store = Path(cfg.features) if cfg.features else default_store(src, encoder)
    plan = PriorShards.build(src, encoder, engine_from(cfg), store, cfg.shard_frames, cfg.remote_base)
    t0 = time.perf_counter()
    results = plan.encode()
    dt = time.perf_counter() - t0
    computed = [r for r in results if r["computed"]]
    ShardStore(store).write_manifest(
        {
            "kind": "behavior_latents",
            "source": {"root": str(src.root), "repo_id": src.repo_id, "revision": src.revision},
            "job": plan.latent_job.job_key,
            "latent_dim": encoder.params.latent,
            "shard_frames": cfg.shard_frames,
            "frames": int(sum(r["rows"] for r in results)),
            "shards": [
                {"shard": s.shard_id, "key": r["key"], "url": s.url, "rows": s.rows, "row_start": s.row_start}
                for s, r in zip(plan.shards, results, strict=True)
            ],
        }
    )
    frames_done = sum(r["rows"] for r in computed)
    return {
        "dir": str(store),
        "engine": cfg.name,
        "shards": len(results),
        "computed": len(computed),
        "reused": len(results) - len(computed),
        "frames": int(sum(r["rows"] for r in results)),
        "seconds": round(dt, 3),
        "frames_per_s": frames_done / dt if frames_done and dt > 0 else 0.0,
    }
