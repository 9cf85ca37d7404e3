"""Language stage: rank prior episodes by instruction similarity to each query (paper §IV-B).

Instructions are embedded once per *distinct* string (a prior has far fewer tasks than episodes)
with the same embedder clustering uses, then every episode inherits its instruction's vector, and
faiss over the normalised vectors (Flat, exact; IVF above a documented size) gives cosine top-M per
query. The union over queries keeps, per episode, the best query as its attribution and every
matching query in ``subtasks``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hsr_curate.console import warn
from hsr_curate.retrieve.frames import resolve_count

#: below this best cosine similarity a query "matches nothing" in the prior (MiniLM: unrelated ≈ 0-0.2)
MIN_SIMILARITY = 0.25


def episode_vectors(episodes: pd.DataFrame, embedder) -> np.ndarray:
    """float32 [n_episodes, d]: each episode's instruction embedding (distinct strings embedded once)."""
    tasks = episodes["task"].astype(str)
    uniq, inv = np.unique(tasks.to_numpy(), return_inverse=True)
    vecs = embedder.embed([str(t) for t in uniq])
    return np.ascontiguousarray(vecs[inv], dtype=np.float32)


def cosine_top_m(vectors: np.ndarray, queries: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(similarity [q, m], row index [q, m]) of the ``m`` nearest rows per query.

    Exact (faiss Flat) up to :data:`hsr_curate.scale.index.IVF_MIN_ROWS` episodes, IVF above
    (recall measured against Flat in ``tests/scale/test_index.py``, ``benchmarks/index_recall.py``).
    """
    from hsr_curate.scale.index import build_index

    return build_index(vectors, kind="auto").search(queries, m)


def language_stage(
    episodes: pd.DataFrame,
    queries: list[str],
    top: float,
    embedder,
    min_similarity: float = MIN_SIMILARITY,
    gates: list[np.ndarray | None] | None = None,
) -> tuple[pd.DataFrame, list[dict]]:
    """Top-M prior episodes per query, unioned with attribution.

    Returns (``episode_index``, ``length``, ``subtask`` (best query), ``score`` (its cosine),
    ``subtasks`` (all matching query indices)) and per-query facts. A query whose best similarity is
    under ``min_similarity`` matches nothing: it is warned about and contributes no episode.
    ``gates[q]``, a boolean mask over ``episodes``, restricts query q to those episodes (the
    episodes of the plan subtask's skill): at most M of them, ranked by the same cosine.
    """
    m = resolve_count(top, len(episodes))
    vecs = episode_vectors(episodes, embedder)
    qv = embedder.embed(list(queries))
    sim, idx = cosine_top_m(vecs, qv, m)
    per_query: list[dict] = []
    hits = []
    for q, text in enumerate(queries):
        best = float(sim[q, 0])
        matched = best >= min_similarity
        if not matched:
            warn(f"subtask {q} '{text}' matches nothing in the prior (best similarity {best:.2f}); skipped")
        rows_q, sims_q = idx[q], sim[q]
        gate = gates[q] if gates is not None else None
        if matched and gate is not None and gate.any():
            cand = np.flatnonzero(gate)
            s_c = vecs[cand] @ qv[q]
            order = np.argsort(-s_c, kind="stable")[:m]
            rows_q, sims_q = cand[order], s_c[order]
        n_q = int((rows_q >= 0).sum()) if matched else 0
        per_query.append(
            {
                "subtask": q,
                "instruction": text,
                "best_similarity": best,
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
    h = h[h["row"] >= 0]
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
