"""Cosine top-k over instruction embeddings that stays fast at DROID-sized priors.

The language stage searches unit vectors by inner product. Exact ``IndexFlatIP`` costs O(n·d) per
query and nothing to build, which is the right trade below :data:`IVF_MIN_ROWS`; above it an
inverted file (``IndexIVFFlat``: k-means cells, only the ``nprobe`` nearest cells scanned) keeps
search sub-linear at a measured recall ≥ 0.95. ``ivfpq`` additionally compresses the vectors
(``IndexIVFPQ``) and re-ranks its candidates by exact inner product, so similarities stay exact.

Every build is deterministic for a given ``seed``: the training subsample and the k-means seed
both come from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hsr_curate.errors import HsrError

#: rows above which ``kind="auto"`` builds IVF instead of Flat. Measured here (2 shared cores,
#: ``benchmarks/index_recall.py``, 10 queries, k = 10 000): Flat builds in 0.1-0.2 s and searches in
#: 0.10 s at 100k x 384 and 0.37 s at 1M x 64, while the IVF build takes 18 s at 100k x 64 and 214 s at
#: 1M x 64 and only pays back after ~1.6k / ~8.9k queries. A language stage asks a handful of
#: queries once, so exact search wins well past 1M rows (~1 s per 10 queries at 1M x 384); IVF is
#: for larger priors or an index kept and queried many times.
IVF_MIN_ROWS = 2_000_000

Kind = Literal["auto", "flat", "ivf", "ivfpq"]

#: k-means training points per IVF cell: faiss warns under 39; more buys little recall but costs
#: build time linearly
TRAIN_PER_CELL = 64
#: k-means iterations for the coarse quantizer
KMEANS_NITER = 10
#: exact re-rank depth of ``ivfpq``: PQ distances pick ``RERANK_FACTOR * k`` candidates
RERANK_FACTOR = 4
#: IVF scans at least this many times k rows (in expectation), so large k (top-10% of a prior) is
#: not starved by a small nprobe. Measured recall@10 000: 0.998 at 100k rows, 0.89 at 1M (8% of
#: cells scanned) on a hard synthetic tail; raise it where large-k recall matters more than speed
K_COVERAGE = 8


def default_nlist(n: int) -> int:
    """~4·√n cells, at most n/39 (faiss' minimum training points per cell) and at most 65 536."""
    return int(max(1, min(round(4 * math.sqrt(n)), n // 39, 65_536)))


def default_nprobe(nlist: int) -> int:
    """Cells scanned per query for small k: nlist/16, at least 16.

    Measured recall@10 vs Flat on 200-cluster synthetic data: 1.0 at 100k and 1M rows (nprobe 8 of
    1789 cells already gives 0.96 at 200k); the margin is for real embeddings, which cluster less.
    """
    return int(min(nlist, max(16, nlist // 16)))


def _as_f32(x: np.ndarray, name: str) -> np.ndarray:
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.ndim != 2:
        raise HsrError(f"{name}: expected a 2-D array [rows, dim], got shape {x.shape}")
    return x


@dataclass
class VectorIndex:
    """A built index: ``.kind`` is what was built (``"flat"``, ``"ivf"`` or ``"ivfpq"``)."""

    kind: str
    index: object  # faiss.Index
    n: int
    d: int
    nlist: int = 0
    nprobe: int = 0

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(cosine [q, k] float32, row index [q, k] int64), best first; rows past n are -1 like faiss."""
        q = _as_f32(queries, "queries")
        if q.shape[1] != self.d:
            raise HsrError(f"queries have dim {q.shape[1]}, the index has {self.d}")
        if k < 1:
            raise HsrError(f"k must be >= 1, got {k}")
        if self.kind == "flat":
            return self.index.search(q, k)
        # scan enough cells that K_COVERAGE·k rows are expected in them, never fewer than nprobe
        per_cell = self.n / self.nlist
        nprobe = min(self.nlist, max(self.nprobe, math.ceil(K_COVERAGE * min(k, self.n) / per_cell)))
        sim, idx = self._search_ivf(q, k, nprobe)
        # a query whose scanned cells held fewer than min(k, n) rows: rescan all cells (exact)
        short = (idx[:, : min(k, self.n)] < 0).any(axis=1)
        if short.any() and nprobe < self.nlist:
            sim[short], idx[short] = self._search_ivf(q[short], k, self.nlist)
        return sim, idx

    def _search_ivf(self, q: np.ndarray, k: int, nprobe: int) -> tuple[np.ndarray, np.ndarray]:
        import faiss

        params = faiss.SearchParametersIVF(nprobe=nprobe)
        if self.kind == "ivfpq":
            params = faiss.IndexRefineSearchParameters(k_factor=RERANK_FACTOR, base_index_params=params)
        return self.index.search(q, k, params=params)


def build_index(
    vectors: np.ndarray,
    kind: Kind = "auto",
    *,
    nlist: int | None = None,
    nprobe: int | None = None,
    seed: int = 0,
) -> VectorIndex:
    """Index L2-normalised float32 ``vectors`` [n, d] for inner-product (= cosine) search.

    ``auto`` is Flat up to :data:`IVF_MIN_ROWS` rows and IVF above. ``nlist`` defaults to
    :func:`default_nlist`, ``nprobe`` to :func:`default_nprobe`; IVF cells are trained on a
    ``seed``-drawn subsample of ``TRAIN_PER_CELL · nlist`` rows.
    """
    import faiss

    x = _as_f32(vectors, "vectors")
    n, d = x.shape
    if kind == "auto":
        kind = "ivf" if n > IVF_MIN_ROWS else "flat"
    if kind == "flat":
        index = faiss.IndexFlatIP(d)
        index.add(x)
        return VectorIndex("flat", index, n, d)
    if kind not in ("ivf", "ivfpq"):
        raise HsrError(f"index kind {kind!r}: expected auto, flat, ivf or ivfpq")
    nlist = default_nlist(n) if nlist is None else int(nlist)
    if not 1 <= nlist <= n:
        raise HsrError(f"nlist={nlist}: needs 1 <= nlist <= {n} rows")
    nprobe = default_nprobe(nlist) if nprobe is None else int(nprobe)
    if not 1 <= nprobe <= nlist:
        raise HsrError(f"nprobe={nprobe}: needs 1 <= nprobe <= nlist={nlist}")
    quantizer = faiss.IndexFlatIP(d)
    if kind == "ivf":
        index = faiss.IndexIVFFlat(quantizer, d, nlist, faiss.METRIC_INNER_PRODUCT)
        ivf = index
    else:
        m = next((m for m in (d // 8, d // 4, d // 2, d) if m >= 1 and d % m == 0), d)
        if n < 256:
            raise HsrError(f"ivfpq needs >= 256 rows to train its 8-bit codebooks, got {n}")
        ivf = faiss.IndexIVFPQ(quantizer, d, nlist, m, 8, faiss.METRIC_INNER_PRODUCT)
        index = faiss.IndexRefineFlat(ivf)
    ivf.cp.seed = seed
    ivf.cp.niter = KMEANS_NITER
    ivf.cp.max_points_per_centroid = TRAIN_PER_CELL  # faiss would otherwise subsample on its own
    rng = np.random.default_rng(seed)
    n_train = min(n, max(TRAIN_PER_CELL * nlist, 256 if kind == "ivfpq" else 0))
    sample = x if n_train == n else x[np.sort(rng.choice(n, n_train, replace=False))]
    index.train(sample)
    index.add(x)
    return VectorIndex(kind, index, n, d, nlist=nlist, nprobe=nprobe)


def recall_at_k(approx_idx: np.ndarray, exact_idx: np.ndarray) -> float:
    """Mean fraction of each query's exact top-k rows that the approximate top-k found (-1 ignored)."""
    approx_idx, exact_idx = np.asarray(approx_idx), np.asarray(exact_idx)
    if approx_idx.shape[0] != exact_idx.shape[0]:
        raise HsrError(f"recall_at_k: {approx_idx.shape[0]} vs {exact_idx.shape[0]} queries")
    hits = total = 0
    for a, e in zip(approx_idx, exact_idx, strict=True):
        e = e[e >= 0]
        hits += np.isin(e, a[a >= 0]).sum()
        total += e.size
    return float(hits / total) if total else 1.0
