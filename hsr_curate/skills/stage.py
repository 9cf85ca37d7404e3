"""The ``cluster`` stage: prior dataset in, ``skills.json`` + ``episode_skills.parquet`` out.

Reads only the prior's episode table (no frame scan), so it costs one embedding per distinct
instruction (cached) plus K-means. The source dataset is never modified; ``materialize`` writes a
copy with a per-frame ``skill_index`` instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.config import ClusterConfig
from hsr_curate.errors import DataError
from hsr_curate.fsutil import atomic_dir
from hsr_curate.skills.cluster import Clustering, cluster_instructions, describe
from hsr_curate.skills.features import FeatureSpec
from hsr_curate.skills.skillset import EPISODE_SKILLS_FILE, SCHEMA_VERSION, SkillSet, prior_fingerprint


@dataclass(frozen=True)
class ClusterResult:
    """What ``cluster`` wrote and found; ``--json`` prints it (hsr_curate.console.print_json)."""

    out: Path  # the skills dir: skills.json, centroids.npy, episode_skills.parquet
    k: int
    features: str
    n_instructions: int
    n_episodes: int
    episodes: dict  # with / without an instruction (skills.json ``episodes``)
    k_selection: dict
    skills: list[dict]  # skills.json's skills without their instruction lists
    timing_s: dict = field(default_factory=dict)
    plot: Path | None = None  # skills_map.png (--plot)
    materialized: Path | None = None  # the prior's copy with skill_index (--materialize)


def episode_table(episodes: pd.DataFrame, where: str) -> tuple[pd.DataFrame, dict]:
    """The episodes ``cluster`` sees (those with an instruction) and what it left out.

    ``episodes`` needs ``episode_index``, ``length`` and ``variants`` (the episode's instruction
    variants) or ``task``. An episode without any instruction is left out and counted; only a
    prior where every episode lacks one is an error.
    """
    from hsr_curate.data.labels import episode_variants

    eps = episodes.assign(variants=[[v.strip() for v in vs] for vs in episode_variants(episodes)])
    has = eps["variants"].map(len) > 0
    if not has.any():
        raise DataError(
            f"{where}: none of the {len(eps)} episodes has an instruction (empty task / instruction "
            "keys); pass --instruction-keys to name the columns that hold them"
        )
    counts = {
        "episodes": int(len(eps)),
        "with_instruction": int(has.sum()),
        "without_instruction": int((~has).sum()),
        "without_instruction_examples": eps.loc[~has, "episode_index"].astype(int).tolist()[:5],
    }
    return eps[has].reset_index(drop=True), counts


def episode_skills(eps: pd.DataFrame, c: Clustering) -> pd.DataFrame:
    """Each episode's skill, decided by its variants: a vote where each variant backs its own skill
    with its cosine to that skill's centroid (two paraphrases outvote one odd variant; a vague
    variant such as "tidy up the desk", far from every centroid, weighs little). ``similarity``
    is the best cosine among the variants that backed the winning skill."""
    pos = {t: i for i, t in enumerate(c.instructions)}
    n_var = eps["variants"].map(len).to_numpy()
    owner = np.repeat(np.arange(len(eps)), n_var)
    rows = np.array([pos[t] for vs in eps["variants"] for t in vs], dtype=np.int64)
    label, cos = c.labels[rows], c.similarity[rows]
    votes = np.zeros((len(eps), c.k), np.float64)
    np.add.at(votes, (owner, label), np.maximum(cos, 0) + 1e-9)
    skill = votes.argmax(1)
    best = np.full(len(eps), -np.inf)
    won = label == skill[owner]
    np.maximum.at(best, owner[won], cos[won])
    return pd.DataFrame(
        {
            "episode_index": eps["episode_index"].astype("int64").to_numpy(),
            "skill_index": skill.astype("int64"),
            "similarity": best.astype("float32"),
        }
    )


def build_skillset(
    episodes: pd.DataFrame, cfg: ClusterConfig, embedder, source: dict | None = None
) -> tuple[SkillSet, pd.DataFrame, Clustering]:
    """Cluster the instructions of ``episodes``; returns the skill set and the episode→skill table.

    K-means sees every distinct instruction variant; ``n_episodes``/``n_frames`` of a skill count
    the episodes whose skill it is (each episode once, however many variants it has).
    """
    eps, counts = episode_table(episodes, "episodes")
    pairs = eps[["episode_index", "length", "variants"]].explode("variants")
    per_instr = pairs.groupby("variants", sort=False).agg(
        n_ep=("episode_index", "size"), n_fr=("length", "sum")
    )
    instructions = per_instr.index.tolist()
    spec = FeatureSpec(kind=cfg.features)
    c = cluster_instructions(
        instructions,
        embedder,
        spec,
        k=cfg.k,
        seed=cfg.seed,
        restarts=cfg.restarts,
        episode_counts=per_instr["n_ep"].tolist(),
        weight_by_episodes=cfg.weight_by_episodes,
        k_range=tuple(cfg.k_range),
    )
    rows = describe(c, per_instr["n_ep"].to_dict(), per_instr["n_fr"].to_dict())
    ep_sk = episode_skills(eps, c)
    frames = eps["length"].to_numpy(np.int64)
    for r in rows:  # episodes by decided skill, not by variant (an episode counts once)
        mine = ep_sk["skill_index"].to_numpy() == r["skill_index"]
        r["n_episodes"], r["n_frames"] = int(mine.sum()), int(frames[mine].sum())
        r["mean_length"] = round(r["n_frames"] / r["n_episodes"], 2) if r["n_episodes"] else 0.0
    data = {
        "schema_version": SCHEMA_VERSION,
        "source": source or {},
        "config": cfg.model_dump(mode="json"),
        "embedder": {"model": cfg.embedder.model or embedder.name, "dim": int(c.features.shape[1])},
        "features": spec.to_dict(),
        "k": c.k,
        "k_selection": {"method": "silhouette" if c.k_curve else "fixed", "curve": c.k_curve},
        "n_instructions": len(instructions),
        "n_episodes": int(len(eps)),
        "episodes": counts,
        "skills": rows,
    }
    ss = SkillSet(data, c.centroids)
    ss._embedder = embedder
    return ss, ep_sk, c


def run_cluster(
    prior: str | Path,
    out: str | Path,
    cfg: ClusterConfig,
    overwrite: bool = False,
    materialize: str | Path | None = None,
    plot: bool = False,
    mapping: str | None = None,
    instruction_keys: list[str] | None = None,
    timings: dict | None = None,
    embedder=None,
) -> ClusterResult:
    """The whole stage; returns what it wrote and found (``timings``: seconds per step).

    ``embedder`` replaces the engine's sharded embedder (benchmarks time the rest of the stage with
    a stand-in); anything with ``embed(texts) -> float32[n, d]`` and a ``name``.
    """
    import time

    from hsr_curate.data import open_dataset
    from hsr_curate.scale.engine import engine_from
    from hsr_curate.scale.jobs import ShardedEmbedder

    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    src = open_dataset(prior, mapping=mapping, instruction_keys=instruction_keys)
    timings["open_s"] = round(time.perf_counter() - t0, 3)  # includes importing lerobot
    t0 = time.perf_counter()
    labels = src.labels
    episodes = src.episodes.merge(labels.table[["episode_index", "variants"]], on="episode_index")
    timings["read_labels_s"] = round(time.perf_counter() - t0, 3)
    episode_table(episodes, f"{src.root}/meta/episodes")  # the all-empty error names the prior
    # instruction embeddings run as engine jobs (--engine ray: on Ray workers), identical either way
    emb = embedder or ShardedEmbedder(
        cfg.embedder.model,
        engine=engine_from(cfg.engine),
        cache_dir=cfg.embedder.cache_dir,
        chunk_size=cfg.embedder.batch_size,
    )
    source = {
        "root": str(src.root),
        "repo_id": src.repo_id,
        "revision": src.revision,
        "instruction_keys": labels.instruction_keys,
        "fingerprint": prior_fingerprint(src.episodes),
    }
    t0 = time.perf_counter()
    ss, ep_sk, c = build_skillset(episodes, cfg, emb, source)
    timings["cluster_s"] = round(time.perf_counter() - t0, 3)
    out = Path(out)
    if materialize is not None:  # check before any work is written
        from hsr_curate.fsutil import check_writable

        check_writable(Path(materialize), overwrite, inputs=[src.root, out])
    t0 = time.perf_counter()
    with atomic_dir(out, overwrite=overwrite, inputs=[src.root]) as tmp:
        ss.save(tmp)
        ep_sk.to_parquet(tmp / EPISODE_SKILLS_FILE, index=False)
        if plot:
            from hsr_curate.skills.plot import plot_skill_map

            plot_skill_map(c, ss.names, tmp / "skills_map.png")
    timings["write_s"] = round(time.perf_counter() - t0, 3)
    made = None
    if materialize is not None:
        from hsr_curate.skills.materialize import materialize_skills

        made = Path(materialize_skills(src, ep_sk, ss, materialize, overwrite=overwrite))
    return ClusterResult(
        out=out,
        k=c.k,
        features=cfg.features,
        n_instructions=len(c.instructions),
        n_episodes=int(ss.data["n_episodes"]),
        episodes=ss.data["episodes"],
        k_selection=ss.data["k_selection"],
        skills=[{k: v for k, v in s.items() if k != "instructions"} for s in ss.skills],
        timing_s=timings,
        plot=out / "skills_map.png" if plot else None,
        materialized=made,
    )
