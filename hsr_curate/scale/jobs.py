"""The shard jobs both engines run: VAE latents, per-shard behaviour top-k, instruction embeddings.

Every job is a small picklable dataclass (the encoder travels as bytes, the text model as a path),
so a Ray worker needs nothing but ``hsr_curate`` and read access to the data. Results depend only
on the shard's content and the job's parameters — never on the engine, the worker or the batch the
shard happened to share — which is what makes the ``ray`` engine's output equal the ``local`` one.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from hsr_curate.cache import cache_root, stable_hash
from hsr_curate.latent.behavior import BehaviorEncoder, Latents, behavior_features, nearest_target_score
from hsr_curate.latent.topk import stable_top
from hsr_curate.scale.engine import Engine, LocalEngine
from hsr_curate.scale.shards import FrameShard, column_numpy, plan_shards, read_shard, source_urls
from hsr_curate.scale.store import ShardStore, latents_table, read_latents

INDEX_COLS = ("index", "episode_index", "frame_index")


@lru_cache(maxsize=4)
def _encoder(blob: bytes):
    return BehaviorEncoder.from_bytes(blob)


# ---- latents, stored per shard ---------------------------------------------------------------------
class StoredLatents:
    """Mixin of every latent job: content-keyed per-shard results in ``store``, computed once.

    A subclass is a frozen dataclass with ``store`` and provides ``job_key`` (what the latents
    depend on besides the shard's content), ``latent_dim`` and ``encode(shard)``.
    """

    store: str | None
    job_key: str
    latent_dim: int

    def encode(self, shard: FrameShard) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def key(self, shard: FrameShard) -> str:
        return shard.key(self.job_key)

    def has(self, shard: FrameShard) -> bool:
        return bool(self.store) and ShardStore(self.store).has(self.key(shard))

    def compute(self, shard: FrameShard) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(index, episode_index, frame_index, z) of the shard, from the store when it is there."""
        k = self.key(shard)
        st = ShardStore(self.store) if self.store else None
        if st is not None and st.has(k):
            return read_latents(st.read(k))
        out = self.encode(shard)
        if st is not None:
            st.write(k, latents_table(*out))
        return out

    def __call__(self, shard: FrameShard) -> dict:
        k = self.key(shard)
        if self.has(shard):
            return {"shard": shard.shard_id, "key": k, "rows": shard.rows, "computed": False}
        t0 = time.perf_counter()
        self.compute(shard)
        dt = time.perf_counter() - t0  # in-worker seconds: what a cluster projection scales
        return {"shard": shard.shard_id, "key": k, "rows": shard.rows, "computed": True, "seconds": dt}


@dataclass(frozen=True)
class LatentJob(StoredLatents):
    """Behaviour-VAE latents of a shard's frames (state-action)."""

    encoder: bytes
    state_cols: tuple[str, ...]
    action_cols: tuple[str, ...]
    store: str | None = None

    @property
    def job_key(self) -> str:
        return stable_hash("latents/v1", self.encoder, self.state_cols, self.action_cols)

    @property
    def latent_dim(self) -> int:
        return _encoder(self.encoder).params.latent

    def encode(self, shard: FrameShard) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = read_shard(shard, [*INDEX_COLS, *dict.fromkeys((*self.state_cols, *self.action_cols))])
        x = behavior_features(column_numpy(t, self.state_cols), column_numpy(t, self.action_cols))
        z = _encoder(self.encoder).transform(x)
        ids = tuple(t.column(c).to_numpy().astype(np.int64) for c in INDEX_COLS)
        return (*ids, z)


# ---- scores of a shard's frames against the target -------------------------------------------------
_E = np.zeros(0, np.int64)
_TOP_COLS = ("index", "episode_index", "frame_index", "score")
_SAMPLE_COLS = tuple(f"sample_{c}" for c in _TOP_COLS)
_EMPTY_TOP = {
    **{c: _E for c in (*_TOP_COLS[:3], *_SAMPLE_COLS[:3])},
    "score": np.zeros(0),
    "sample_score": np.zeros(0),
    "scored": 0,
}


def sample_key(index: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random key per global frame index (splitmix64).

    The ``n`` frames with the smallest keys are a uniform sample of the scored frames that does not
    depend on how the frames were cut into shards or in which order shards finished, so the local
    and Ray engines keep the same sample (what the report's score histogram is drawn from).
    """
    with np.errstate(over="ignore"):
        z = np.asarray(index, np.uint64) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _bottom(index: np.ndarray, n: int) -> np.ndarray:
    """Positions of the ``n`` smallest sample keys (ties by index: a total order)."""
    return np.lexsort((index, sample_key(index)))[:n]


def _scored(latents: StoredLatents, z_target: np.ndarray, shard: FrameShard, episodes: np.ndarray | None):
    """(index, episode, frame, s(f)) of the shard's frames (within ``episodes``), or None when empty."""
    got = _latents_in(latents, shard, episodes)
    if got is None:
        return None
    idx, ep, fr, z = got
    return idx, ep, fr, nearest_target_score(z, z_target)


def _latents_in(latents: StoredLatents, shard: FrameShard, episodes: np.ndarray | None):
    """(index, episode, frame, z) of the shard's frames (within ``episodes``), or None when empty."""
    if episodes is not None and not latents.has(shard):
        ep_only = read_shard(shard, ["episode_index"]).column("episode_index").to_numpy()
        if not np.isin(ep_only, episodes).any():
            return None  # nothing of D_lang here: skip reading and encoding the shard
    idx, ep, fr, z = latents.compute(shard)
    if episodes is not None:
        m = np.isin(ep, episodes)
        idx, ep, fr, z = idx[m], ep[m], fr[m], z[m]
    return None if len(idx) == 0 else (idx, ep, fr, z)


@dataclass(frozen=True)
class ScoreJob:
    """Per shard: s(f) of every frame of ``episodes`` (all: None), in frame order."""

    latents: StoredLatents
    z_target: np.ndarray
    episodes: np.ndarray | None = None

    def __call__(self, shard: FrameShard):
        return _scored(self.latents, self.z_target, shard, self.episodes)


@dataclass(frozen=True)
class TopKJob:
    """Per shard: s(f) = max_j −‖z_f − z_j^target‖₂ over the frames of ``episodes`` (all: None), top
    ``k``, plus s(f) of the shard's ``sample`` frames with the smallest :func:`sample_key`."""

    latents: StoredLatents
    z_target: np.ndarray
    k: int
    episodes: np.ndarray | None = None
    sample: int = 0  # also keep s(f) of a uniform sample of this many scored frames (see sample_key)

    def __call__(self, shard: FrameShard) -> dict:
        got = _scored(self.latents, self.z_target, shard, self.episodes)
        if got is None:
            return _EMPTY_TOP
        idx, ep, fr, sc = got
        top = stable_top(sc, idx, self.k)
        cols = (idx, ep, fr, sc)
        out = {c: v[top] for c, v in zip(_TOP_COLS, cols, strict=True)}
        pick = _bottom(idx, self.sample)
        out.update({c: v[pick] for c, v in zip(_SAMPLE_COLS, cols, strict=True)})
        out["scored"] = len(idx)
        return out


@dataclass(frozen=True)
class ScoreRangeJob:
    """Per shard: (min, max) of s(f) — the normalisation of Behavior Retrieval's threshold rule."""

    latents: StoredLatents
    z_target: np.ndarray
    episodes: np.ndarray | None = None  # the candidate pool (all: None)

    def __call__(self, shard: FrameShard) -> tuple[float, float]:
        got = _scored(self.latents, self.z_target, shard, self.episodes)
        return (np.inf, -np.inf) if got is None else (float(got[3].min()), float(got[3].max()))


@dataclass(frozen=True)
class AboveJob:
    """Per shard: every frame with s(f) ≥ ``cutoff`` (a threshold selection, exact on any engine),
    plus s(f) of the shard's ``sample`` frames with the smallest :func:`sample_key`."""

    latents: StoredLatents
    z_target: np.ndarray
    cutoff: float
    episodes: np.ndarray | None = None  # the candidate pool (all: None)
    sample: int = 0

    def __call__(self, shard: FrameShard) -> dict:
        got = _scored(self.latents, self.z_target, shard, self.episodes)
        if got is None:
            return _EMPTY_TOP
        idx, ep, fr, sc = got
        m = sc >= self.cutoff
        cols = (idx, ep, fr, sc)
        out = {c: v[m] for c, v in zip(_TOP_COLS, cols, strict=True)}
        pick = _bottom(idx, self.sample)
        out.update({c: v[pick] for c, v in zip(_SAMPLE_COLS, cols, strict=True)})
        out["scored"] = len(idx)
        return out


def merge_top_k(parts: Sequence[dict], k: int | None, sample: int = 0) -> dict:
    """Global top-``k`` (all: None) from per-shard lists (same total order as :func:`stable_top`),
    and the global score sample of ``sample`` frames from the per-shard ones."""
    cat = {c: np.concatenate([p[c] for p in parts]) for c in _TOP_COLS}
    top = stable_top(cat["score"], cat["index"], len(cat["index"]) if k is None else k)
    out = {c: v[top] for c, v in cat.items()}
    smp = {c: np.concatenate([p.get(c, _EMPTY_TOP[c]) for p in parts]) for c in _SAMPLE_COLS}
    pick = _bottom(smp["sample_index"], sample)
    out.update({c: v[pick] for c, v in smp.items()})
    out["scored"] = int(sum(p["scored"] for p in parts))
    return out


# ---- prior-level entry points --------------------------------------------------------------------
@dataclass(frozen=True)
class _LatentArrays:
    """A shard's (index, episode, frame, z) (of ``episodes``; all: None), computed or read from the
    store; None when the shard has none of them."""

    job: StoredLatents
    episodes: np.ndarray | None = None

    def __call__(self, shard: FrameShard):
        return _latents_in(self.job, shard, self.episodes)


@dataclass
class PriorShards:
    """A prior's shard plan and a latent job over it (what encode / rerank / BR / FR share)."""

    shards: list[FrameShard]
    latent_job: StoredLatents
    engine: Engine = field(default_factory=LocalEngine)

    @classmethod
    def build(
        cls,
        src,
        encoder,
        engine: Engine | None = None,
        store: str | Path | None = None,
        shard_frames: int | None = None,
        remote_base: str | None = None,
    ) -> PriorShards:
        job = LatentJob(
            encoder.to_bytes(),
            tuple(src.keys("state")),
            tuple(src.keys("action")),
            str(store) if store else None,
        )
        return cls.over(src, job, engine, shard_frames, remote_base)

    @classmethod
    def over(
        cls,
        src,
        job: StoredLatents,
        engine: Engine | None = None,
        shard_frames: int | None = None,
        remote_base: str | None = None,
    ) -> PriorShards:
        """Any latent job over ``src``'s shard plan."""
        from hsr_curate.scale.shards import SHARD_FRAMES

        return cls(
            plan_shards(source_urls(src, remote_base), shard_frames or SHARD_FRAMES),
            job,
            engine or LocalEngine(),
        )

    def latents(self, episodes: Sequence[int] | None = None) -> Latents:
        """The latent of every frame (of ``episodes``; all: None) as one :class:`Latents`, in global
        order; shards without any of ``episodes`` are not read."""
        job = _LatentArrays(self.latent_job, _episode_set(episodes))
        parts = [p for p in self.engine.map(job, self.shards, desc="latent shards") if p is not None]
        if not parts:
            d = self.latent_job.latent_dim
            return Latents(np.zeros((0, d), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64))
        return Latents(*(np.concatenate([p[i] for p in parts]) for i in (3, 1, 2)))

    def scores(
        self, z_target: np.ndarray, episodes: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s(f), episode_index, frame_index) of every frame (of ``episodes``), global order."""
        job = ScoreJob(self.latent_job, np.ascontiguousarray(z_target, np.float32), _episode_set(episodes))
        parts = [p for p in self.engine.map(job, self.shards, desc="score shards") if p is not None]
        if not parts:
            return np.zeros(0), _E, _E
        return tuple(np.concatenate([p[i] for p in parts]) for i in (3, 1, 2))

    def encode(self) -> list[dict]:
        """Latents of every shard into the store (finished shards are skipped)."""
        return self.engine.map(self.latent_job, self.shards, desc="encode shards")

    def top_k(
        self, z_target: np.ndarray, k: int, episodes: Sequence[int] | None = None, sample: int = 0
    ) -> dict:
        """Exact top-``k`` frames by s(f), plus ``sample_*`` arrays: s(f) of ``sample`` scored frames."""
        eps = _episode_set(episodes)
        job = TopKJob(self.latent_job, np.ascontiguousarray(z_target, np.float32), int(k), eps, int(sample))
        # fold as shards finish: memory holds at most 2k candidates (+ 2 samples), never every shard's list
        return self.engine.fold(
            job,
            self.shards,
            lambda acc, r: merge_top_k([acc, r], int(k), int(sample)),
            _EMPTY_TOP,
            "rerank shards",
        )

    def above(
        self, z_target: np.ndarray, fraction: float, episodes: Sequence[int] | None = None, sample: int = 0
    ) -> tuple[dict, float]:
        """Frames (of ``episodes``; all: None) whose min-max normalised s(f) is ≥ ``fraction``
        (Behavior Retrieval's rule), and the cutoff in s: one pass for the range, one for the
        selection; with ``sample``, also the ``sample_*`` score arrays of :meth:`top_k`."""
        zt = np.ascontiguousarray(z_target, np.float32)
        eps = _episode_set(episodes)
        lo, hi = self.engine.fold(
            ScoreRangeJob(self.latent_job, zt, eps),
            self.shards,
            lambda acc, r: (min(acc[0], r[0]), max(acc[1], r[1])),
            (np.inf, -np.inf),
            "score range",
        )
        cutoff = lo + fraction * (hi - lo)
        job = AboveJob(self.latent_job, zt, cutoff, eps, int(sample))
        parts = self.engine.map(job, self.shards, desc="threshold shards")
        return merge_top_k([_EMPTY_TOP, *parts], None, int(sample)), float(cutoff)


def _episode_set(episodes: Sequence[int] | None) -> np.ndarray | None:
    return None if episodes is None else np.unique(np.asarray(list(episodes), np.int64))


def default_store(src, encoder) -> Path:
    """Where a prior's latents live unless ``--features`` says otherwise (content-keyed)."""
    return cache_root() / "features" / stable_hash(str(src.root.resolve()), encoder.to_bytes(), length=16)


# ---- instruction embeddings -----------------------------------------------------------------------
@dataclass(frozen=True)
class EmbedJob:
    """Embeddings of one chunk of distinct strings (a chunk is a fixed slice of the sorted set)."""

    model_ref: str

    def __call__(self, chunk: tuple[str, ...]) -> np.ndarray:
        import torch

        from hsr_curate.text import _load

        model = _load(self.model_ref)
        # one thread: a transformer's small-batch kernels round differently with the thread count,
        # and a Ray worker has one; embedding distinct instructions is never the bottleneck
        before = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            v = model.encode(list(chunk), batch_size=len(chunk), normalize_embeddings=True)
        finally:
            torch.set_num_threads(before)
        return np.asarray(v, np.float32)


class ShardedEmbedder:
    """The :class:`~hsr_curate.text.TextEmbedder` interface, computed as engine jobs over chunks.

    Why not the per-string cache: a transformer's output for a string moves in the 7th digit with
    the batch it is padded into, so per-string caching makes results depend on history. Here the
    distinct strings are sorted and cut into fixed chunks of ``chunk_size``; a chunk's vectors are
    a pure function of its strings, cached under their hash, and identical on every engine.
    """

    def __init__(
        self,
        model: str | None = None,
        engine: Engine | None = None,
        cache_dir: Path | None = None,
        chunk_size: int | None = None,
    ) -> None:
        from hsr_curate.config import EmbedderConfig, config_default
        from hsr_curate.text import DEFAULT_MODEL_ALIAS, model_identity, resolve_model

        chunk_size = chunk_size or config_default(EmbedderConfig, "batch_size")
        self.name = model or DEFAULT_MODEL_ALIAS
        self.model_ref = resolve_model(model)
        self._identity = model_identity(self.model_ref)
        self.engine = engine or LocalEngine()
        self.chunk_size = chunk_size
        self.store = ShardStore(
            Path(cache_dir) / "chunks"
            if cache_dir
            else cache_root() / "embedding-chunks" / stable_hash(self._identity)
        )
        self._dim: int | None = None
        self.last_computed = 0

    @property
    def dim(self) -> int:
        if self._dim is None:
            from hsr_curate.text import _load

            self._dim = int(_load(self.model_ref).get_sentence_embedding_dimension())
        return self._dim

    def _chunk_key(self, chunk: tuple[str, ...]) -> str:
        return stable_hash("embed/v1", self._identity, list(chunk), length=24)

    def _read_chunk(self, key: str, chunk: tuple[str, ...]) -> np.ndarray:
        t = self.store.read(key)
        if t.column("text").to_pylist() != list(chunk):
            raise RuntimeError(f"{self.store.path(key)}: embedding chunk does not match its key")
        col = t.column("vector").combine_chunks()
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)

    def embed(self, texts: Sequence[str], show_progress: bool = False) -> np.ndarray:
        import pyarrow as pa

        texts = [str(t) for t in texts]
        if not texts:
            return np.zeros((0, self.dim), np.float32)
        uniq = sorted(set(texts))
        chunks = [tuple(uniq[i : i + self.chunk_size]) for i in range(0, len(uniq), self.chunk_size)]
        keys = [self._chunk_key(c) for c in chunks]
        todo = [i for i, k in enumerate(keys) if not self.store.has(k)]
        self.last_computed = sum(len(chunks[i]) for i in todo)
        fresh: dict[int, np.ndarray] = {}
        if todo:
            vecs = self.engine.map(EmbedJob(self.model_ref), [chunks[i] for i in todo], desc="embed chunks")
            for i, v in zip(todo, vecs, strict=True):
                arr = pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), pa.float32()), v.shape[1])
                self.store.write(keys[i], pa.table({"text": list(chunks[i]), "vector": arr}))
                fresh[i] = v
        table = {}
        for i, (c, k) in enumerate(zip(chunks, keys, strict=True)):
            v = fresh[i] if i in fresh else self._read_chunk(k, c)  # just computed: no re-read
            table.update(zip(c, v, strict=True))
        self._dim = next(iter(table.values())).shape[0]
        return np.stack([table[t] for t in texts]).astype(np.float32)
