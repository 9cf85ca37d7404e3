"""The one protocol every retrieval method implements, and the context they share.

A method only *selects*: it turns a :class:`RetrievalContext` (prior, target demos, plan subtasks,
config) into a :class:`Selection` (manifest rows per retrieval set). Writing datasets, cards and summaries
is the pipeline's job and identical for every method, so HSR and the baselines produce the same
artifact set and differ only in what they pick. Expensive shared inputs (the behaviour encoder,
latents, instruction embeddings) are computed lazily once per context and reused by all methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd

from hsr_curate.config import RetrieveConfig
from hsr_curate.data import Source
from hsr_curate.data.manifest import RETRIEVAL_SETS
from hsr_curate.errors import HsrError

MANIFEST_COLUMNS = [
    "episode_index",  # in the source prior
    "from_frame",  # episode-local, inclusive
    "to_frame",  # episode-local, exclusive
    "stage",  # the retrieval set: lang | rerank (hsr), else the method's (data.manifest.RETRIEVAL_SETS)
    "subtask",  # the query (plan subtask or full instruction) this row is attributed to; "" when none
    "subtask_index",  # its index in retrieval.json "queries"; -1 when none
    "score",  # higher is better; what it measures is score_kind
    "score_kind",  # a key of SCORE_KINDS
    "weight",  # importance weight (iwr); 1.0 for methods without weights
    "source",
    "source_revision",
    "task",  # the prior episode's instruction (lets reports run without the prior)
    "subtasks",  # every query that retrieved this row ("0,2"), for per-subtask attribution
]

#: what a manifest row's ``score`` is (its ``score_kind``), per method and retrieval set
SCORE_KINDS = {
    "cosine": "cosine similarity of instruction embeddings (language stage: hsr lang, language)",
    "neg_l2": "max over target frames of -L2 distance in the method's latent (hsr rerank, br, flow)",
    "log_weight": "mean log importance weight, log p_target - log p_prior, over the row's frames (iwr)",
    "neg_dtw": "-(subsequence DTW cost) of the best match covering the frame (strap)",
    "none": "no score: the method ranks nothing (random, all); score is NaN",
}

#: frames whose behaviour score s(f) a method keeps in ``behavior_scores.parquet`` (a uniform sample
#: of all it scored, so the report can draw the score distribution and the top-F % cut line)
SCORE_SAMPLE = 20_000
SCORES_FILE = "behavior_scores.parquet"


@dataclass
class Selection:
    """What a method picked: manifest rows (see ``MANIFEST_COLUMNS``) plus method-specific facts.

    ``scores``: s(f) of a sample of the frames a behaviour-scoring method ranked (``episode_index``,
    ``frame_index``, ``score``), written beside the manifest; None for methods that score nothing.
    """

    rows: pd.DataFrame
    stats: dict = field(default_factory=dict)
    scores: pd.DataFrame | None = None

    def set_rows(self, name: str) -> pd.DataFrame:
        """The rows of retrieval set ``name`` (manifest column ``stage``)."""
        return self.rows[self.rows["stage"] == name]

    @property
    def retrieval_sets(self) -> list[str]:
        """The sets present, in ``RETRIEVAL_SETS`` order (the last one is the final set)."""
        present = set(self.rows["stage"])
        unknown = sorted(present - set(RETRIEVAL_SETS))
        if unknown:  # a method's label without a subset dir: a programming error, not user input
            raise ValueError(f"retrieval set(s) {unknown} not in data.manifest.RETRIEVAL_SETS")
        return [s for s in RETRIEVAL_SETS if s in present]


@dataclass
class TargetDemos:
    """The target task's demonstrations, low-dim only."""

    task: str
    episodes: list[int]
    state: np.ndarray
    action: np.ndarray
    episode_index: np.ndarray
    frame_index: np.ndarray


@dataclass
class RetrievalContext:
    """Inputs of one retrieval (one target task) plus lazily computed shared features."""

    prior: Source
    target: Source
    demos: TargetDemos
    cfg: RetrieveConfig
    subtasks: list[str] = field(default_factory=list)  # the chosen plan's subtask instructions
    plan: dict | None = None
    subtask_skills: list[int | None] = field(default_factory=list)  # the plan's skill_index per subtask
    episode_skills: pd.DataFrame | None = None  # episode_skills.parquet of the plan's skills dir

    # -- queries --------------------------------------------------------------------------------
    def queries(self, decompose: bool | None = None) -> list[str]:
        """Language queries: the plan's subtasks, or the full target instruction."""
        decompose = self.cfg.decompose if decompose is None else decompose
        if not decompose:
            return [self.demos.task]
        if not self.subtasks:
            raise HsrError(
                "--plan: this method decomposes the target and needs a PLAN.json (or --no-decompose)"
            )
        return list(self.subtasks)

    def gates(self, queries: list[str]) -> list[np.ndarray | None] | None:
        """Per query, the mask of prior episodes in its plan skill (None: no skill gating).

        Only when the queries are the plan's subtasks, the plan names a skill per subtask and its
        skills dir's ``episode_skills.parquet`` is available (``skill_gate`` on).
        """
        if not (self.cfg.skill_gate and self.episode_skills is not None and queries == self.subtasks):
            return None
        sk = self.episode_skills.set_index("episode_index")["skill_index"]
        ep_skill = sk.reindex(self.language_episodes["episode_index"].to_numpy()).to_numpy()
        out: list[np.ndarray | None] = []
        for s in self.subtask_skills:
            out.append(None if s is None or s < 0 else ep_skill == s)
        return out

    # -- shared features (computed once per context) --------------------------------------------
    @cached_property
    def engine(self):
        """Where shard jobs run (``--engine``); every result is identical across engines."""
        from hsr_curate.scale.engine import engine_from

        return engine_from(self.cfg.engine)

    @cached_property
    def embedder(self):
        from hsr_curate.scale.jobs import ShardedEmbedder

        e = self.cfg.embedder
        return ShardedEmbedder(e.model, engine=self.engine, cache_dir=e.cache_dir, chunk_size=e.batch_size)

    @cached_property
    def encoder(self):
        from hsr_curate.retrieve.behavior import get_encoder

        return get_encoder(self.prior, self.cfg)

    @cached_property
    def target_latents(self) -> np.ndarray:
        from hsr_curate.latent.behavior import behavior_features

        return self.encoder.transform(behavior_features(self.demos.state, self.demos.action))

    @cached_property
    def prior_shards(self):
        """The prior's shard plan + latent job: rerank and BR score shard by shard, then merge."""
        from hsr_curate.scale.jobs import PriorShards, default_store

        e = self.cfg.engine
        store = e.features or default_store(self.prior, self.encoder)
        return PriorShards.build(self.prior, self.encoder, self.engine, store, e.shard_frames, e.remote_base)

    def behavior_top_k(self, k: int, episodes: list[int] | None = None, sample: int = 0) -> dict:
        """Exact top-``k`` prior frames by s(f) (within ``episodes``, else the candidate pool), as a
        distributed top-k; with ``sample``, also s(f) of that many uniformly sampled scored frames
        (``sample_*`` arrays)."""
        if episodes is None and self.pool.filtered:
            episodes = self.prior_episodes["episode_index"].tolist()
        return self.prior_shards.top_k(self.target_latents, k, episodes, sample)

    @cached_property
    def prior_latents(self):
        """Latents of every candidate frame (IWR / STRAP need them all), from the engine's shard
        jobs (so they come from, and fill, the same feature store as rerank / BR)."""
        return self.in_pool(self.prior_shards.latents())

    @property
    def pool_episodes(self) -> list[int] | None:
        """The candidate episodes when the pool leaves some out (None: every prior episode)."""
        return self.prior_episodes["episode_index"].tolist() if self.pool.filtered else None

    def in_pool(self, lat):
        """``lat`` (any per-frame latents) restricted to the candidate pool — every method's frames
        come from it, whatever features it reads."""
        if not self.pool.filtered:
            return lat
        return lat.take(np.isin(lat.episode_index, self.prior_episodes["episode_index"].to_numpy()))

    # -- the candidate pool (failures out unless asked; see hsr_curate.retrieve.pool) -----------
    @cached_property
    def pool(self):
        from hsr_curate.retrieve.pool import candidate_pool

        return candidate_pool(self.prior, self.cfg.include_failures)

    def vision(self, kind: str):
        """Frame latents of ``kind`` ("flow": FR's optical flow, "image": STRAP's image features)."""
        cache = self.__dict__.setdefault("_vision", {})
        if kind not in cache:
            from hsr_curate.retrieve.vision_features import vision_features

            cache[kind] = vision_features(self, kind)
        return cache[kind]

    @property
    def prior_episodes(self) -> pd.DataFrame:
        """The prior episodes every method may pick from (the candidate pool)."""
        return self.pool.episodes

    @cached_property
    def language_episodes(self) -> pd.DataFrame:
        """Candidate episodes with an instruction: what the language stage ranks."""
        return self.pool.language_episodes


#: the ``RetrieveConfig`` fields each shared part of a retrieval reads; a method's ``reads`` is built
#: from them, and retrieval.json ``parameters`` (and the subset card) record exactly those
LANGUAGE_FIELDS = ("top_episodes", "min_similarity")
BEHAVIOUR_FIELDS = (
    "vae_latent",
    "vae_kl_weight",
    "vae_epochs",
    "vae_hidden",
    "vae_batch_size",
    "vae_lr",
    "vae_max_train_frames",
    "seed",
)
VISION_FIELDS = ("vision", "seed")


@runtime_checkable
class RetrievalMethod(Protocol):
    """HSR and every baseline. ``decomposes``: whether the method reads the plan's subtasks;
    ``ranks_language``: whether it ranks episodes with the language stage (so its selection depends
    on ``hsr_curate.retrieve.language.RULES``, which the bench's retrieval keys include);
    ``reads(cfg)``: the config fields its selection depends on under ``cfg`` (so a card lists no
    setting the method ignored)."""

    name: str
    decomposes: bool
    ranks_language: bool

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]: ...

    def select(self, ctx: RetrievalContext) -> Selection: ...


_DTYPES = {
    "episode_index": "int64",
    "from_frame": "int64",
    "to_frame": "int64",
    "stage": "object",
    "subtask": "object",
    "subtask_index": "int64",
    "score": "float64",
    "score_kind": "object",
    "weight": "float64",
    "source": "object",
    "source_revision": "object",
    "task": "object",
    "subtasks": "object",
}


def finish_rows(df: pd.DataFrame, ctx: RetrievalContext, queries: list[str]) -> pd.DataFrame:
    """Fill the common columns (source, task, subtask text, defaults) and fix dtypes/order.

    Methods emit ``subtask`` as an index into ``queries``; here it becomes ``subtask_index`` plus
    the instruction text in ``subtask``.
    """
    df = df.copy()
    eps = ctx.prior_episodes.set_index("episode_index")
    df["source"] = ctx.prior.repo_id
    df["source_revision"] = ctx.prior.revision
    df["task"] = eps.loc[df["episode_index"].to_numpy(), "task"].to_numpy() if len(df) else []
    idx = df["subtask"].fillna(-1).astype(np.int64) if "subtask" in df else pd.Series(-1, index=df.index)
    df["subtask_index"] = idx
    df["subtask"] = [queries[i] if 0 <= i < len(queries) else "" for i in idx]
    for c, default in (("score", np.nan), ("score_kind", "none"), ("weight", 1.0)):
        if c not in df:
            df[c] = default
    bad = set(df["score_kind"]) - set(SCORE_KINDS)
    if bad or df.loc[df["score_kind"] == "none", "score"].notna().any():  # a method forgot to name it
        raise HsrError(f"retrieve: scored manifest rows without a known score_kind ({sorted(bad) or 'none'})")
    if "subtasks" not in df:
        df["subtasks"] = None
    df["subtasks"] = [
        s if isinstance(s, str) else ("" if int(t) < 0 else str(int(t)))
        for s, t in zip(df["subtasks"], df["subtask_index"], strict=True)
    ]
    df = df[MANIFEST_COLUMNS].astype(_DTYPES)
    return df.sort_values(["stage", "episode_index", "from_frame"]).reset_index(drop=True)


def score_sample(top: dict) -> tuple[pd.DataFrame, dict]:
    """``behavior_scores.parquet`` rows and the ``retrieval.json`` facts of one behaviour top-k.

    ``cut`` is the lowest kept score: every frame scoring above it was kept (the top-F % line).
    """
    df = pd.DataFrame(
        {
            "episode_index": np.asarray(top["sample_episode_index"], np.int64),
            "frame_index": np.asarray(top["sample_frame_index"], np.int64),
            "score": np.asarray(top["sample_score"], np.float32),
        }
    ).sort_values(["episode_index", "frame_index"], ignore_index=True)
    kept = len(top["score"])
    facts = {
        "file": SCORES_FILE,
        "scored": int(top["scored"]),
        "kept": kept,
        "cut": float(np.min(top["score"])) if kept else None,
        "sampled": len(df),
    }
    return df, facts
