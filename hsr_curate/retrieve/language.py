"""Language stage: rank prior episodes by instruction similarity to each query (paper §IV-B).

Instructions are embedded once per *distinct* string (a prior has far fewer tasks than episodes)
with the same embedder clustering uses. An episode may carry several instruction *variants*
(DROID: up to three paraphrases; the ``variants`` column of the episode table): its similarity to a
query is the best over its non-empty variants. faiss over the normalised distinct instructions
(Flat, exact; IVF above a documented size) gives cosine top-M episodes per query; episodes with
equal similarity (the same instruction) rank in episode order, on any CPU. The union over
queries keeps, per episode, the best query as its attribution and every matching query in
``subtasks``. Episodes without any instruction are not ranked (the caller counts them).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hsr_curate.config import LANG_MIN_SIMILARITY
from hsr_curate.console import warn
from hsr_curate.data.labels import episode_variants
from hsr_curate.errors import HsrError
from hsr_curate.retrieve.frames import resolve_count

#: the language stage's selection rule, bumped when a change keeps other episodes for the same
#: inputs (cached bench retrievals are keyed by it): 2 = equal scores rank in episode order
RULES = 2


def variant_vectors(episodes: pd.DataFrame, embedder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(float32 [n_strings, d] vectors, string of each row [n_rows], episode of each row [n_rows]).

    One row per (episode, variant), so an episode's similarity to a query can be the best over its
    variants. Distinct strings are embedded once (a prior has far fewer instructions than episodes)
    and scored once: episodes that share an instruction get bit-identical similarities, so their
    ties break by episode order on every machine (a matmul over repeated rows does not promise that:
    BLAS kernels block rows differently per CPU, and an unstable top-k reorders ties).
    """
    variants = episode_variants(episodes)
    owner = np.repeat(np.arange(len(variants)), [len(v) for v in variants])
    texts = np.array([t for vs in variants for t in vs], dtype=object)
    if len(texts) == 0:
        return np.zeros((0, 1), np.float32), np.zeros(0, np.int64), owner
    uniq, inv = np.unique(texts.astype(str), return_inverse=True)
    vecs = embedder.embed([str(t) for t in uniq])
    return np.ascontiguousarray(vecs, dtype=np.float32), inv.astype(np.int64), owner


def best_per_episode(rows: np.ndarray, sims: np.ndarray, owner: np.ndarray, m: int):
    """The first ``m`` distinct episodes of ``rows`` ranked by ``sims`` (desc, ties in the order of
    ``rows``), each at its best row."""
    order = np.argsort(-sims, kind="stable")
    eps = owner[rows[order]]
    _, first = np.unique(eps, return_index=True)
    keep = order[np.sort(first)][:m]
    return owner[rows[keep]], sims[keep]


def cosine_top_m(vectors: np.ndarray, queries: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(similarity [q, m], row index [q, m]) of the ``m`` nearest rows per query.

    Exact (faiss Flat) up to :data:`hsr_curate.scale.index.IVF_MIN_ROWS` rows, IVF above
    (recall measured against Flat in ``tests/scale/test_index.py``, ``benchmarks/index_recall.py``).
    """
    from hsr_curate.scale.index import build_index

    return build_index(vectors, kind="auto").search(queries, m)


def _rows_of(strings: np.ndarray, sims: np.ndarray, inv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows whose string is one of ``strings``, in row order, each with its string's similarity."""
    lookup = np.full(int(inv.max()) + 1, -np.inf, np.float32)
    lookup[strings] = sims
    rows = np.flatnonzero(np.isfinite(lookup[inv]))
    return rows, lookup[inv[rows]]


def language_stage(
    episodes: pd.DataFrame,
    queries: list[str],
    top: float,
    embedder,
    min_similarity: float = LANG_MIN_SIMILARITY,
    gates: list[np.ndarray | None] | None = None,
) -> tuple[pd.DataFrame, list[dict]]:
    """Top-M prior episodes per query, unioned with attribution.

    Returns (``episode_index``, ``length``, ``subtask`` (best query), ``score`` (its cosine),
    ``subtasks`` (all matching query indices)) and per-query facts. A query whose best similarity is
    under ``min_similarity`` matches nothing: it is warned about and contributes no episode.
    ``gates[q]``, a boolean mask over ``episodes``, restricts query q to those episodes (the
    episodes of the plan subtask's skill): at most M of them, ranked by the same cosine.
    """
    vecs, inv, owner = variant_vectors(episodes, embedder)
    if len(owner) == 0:
        raise HsrError("language stage: no candidate prior episode has an instruction; nothing to rank")
    m = resolve_count(top, int(len(np.unique(owner))))
    qv = embedder.embed(list(queries))
    n_var = int(np.bincount(owner).max())
    # the best string of each of the top m episodes is among the top m·V strings: every string
    # above it is a variant of a better episode (fewer than m of them, each with at most V variants)
    sim, idx = cosine_top_m(vecs, qv, min(len(vecs), m * n_var))
    per_query: list[dict] = []
    hits = []
    for q, text in enumerate(queries):
        best = float(sim[q, 0])
        matched = best >= min_similarity
        if not matched:
            warn(f"subtask {q} '{text}' matches nothing in the prior (best similarity {best:.2f}); skipped")
        gate = gates[q] if gates is not None else None
        if matched and gate is not None and gate.any():
            cand = np.flatnonzero(gate[owner])
            rows_q, sims_q = best_per_episode(cand, (vecs @ qv[q])[inv[cand]], owner, m)
        else:
            valid = idx[q] >= 0
            rows_q, sims_q = best_per_episode(*_rows_of(idx[q][valid], sim[q][valid], inv), owner, m)
        n_q = len(rows_q) if matched else 0
        per_query.append(
            {
                "subtask": q,
                "instruction": text,
                "best_similarity": best,  # over the whole prior: what "matches nothing" is judged on
                # over the episodes kept: under best_similarity where a skill gate left the best out
                "best_retrieved": float(sims_q.max()) if n_q else None,
                "matched": matched,
                "skill_gated": bool(gate is not None and gate.any()),
                "episodes": n_q,
            }
        )
        if matched:
            hits.append(pd.DataFrame({"row": rows_q, "subtask": q, "score": sims_q.astype(np.float64)}))
    if not hits:
        empty = pd.DataFrame(columns=["episode_index", "length", "subtask", "score", "subtasks"])
        return empty, per_query
    h = pd.concat(hits, ignore_index=True)
    all_subs = h.groupby("row")["subtask"].agg(lambda s: ",".join(str(x) for x in sorted(set(s))))
    best = (
        h.sort_values(["score", "subtask"], ascending=[False, True]).drop_duplicates("row").set_index("row")
    )
    rows = best.index.to_numpy()
    out = pd.DataFrame(
        {
            "episode_index": episodes["episode_index"].to_numpy(np.int64)[rows],
            "length": episodes["length"].to_numpy(np.int64)[rows],
            "subtask": best["subtask"].to_numpy(np.int64),
            "score": best["score"].to_numpy(np.float64),
            "subtasks": all_subs.loc[rows].to_numpy(),
        }
    )
    return out.sort_values("episode_index").reset_index(drop=True), per_query
