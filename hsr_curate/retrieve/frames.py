"""Frame-level selection helpers shared by every method: budgets, top-k, frames → segment rows.

All of it is vectorised numpy: scores live in flat arrays aligned with (episode_index, frame_index)
and a selection becomes contiguous ``[from_frame, to_frame)`` ranges, so a 1M-frame prior never
meets a Python loop over frames.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from hsr_curate.errors import HsrError
from hsr_curate.latent.topk import stable_top


def resolve_count(amount: float, n: int, what: str = "--top-episodes") -> int:
    """``amount`` ≤ 1 is a fraction of ``n`` (at least 1), > 1 a count (at most ``n``)."""
    if amount <= 0:
        raise HsrError(f"{what}: must be > 0 (got {amount})")
    k = max(1, math.ceil(amount * n - 1e-9)) if amount <= 1 else int(round(amount))
    return min(k, n)


def keep_count(fraction: float, n: int, what: str = "--keep-frames") -> int:
    """Frames kept by a fraction; zero kept is an error the user can fix, not an empty dataset."""
    k = int(round(fraction * n))
    if k <= 0:
        raise HsrError(f"{what}: {fraction} of {n} frames keeps zero frames; raise {what}")
    return min(k, n)


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` highest scores (ties broken by position, deterministic), sorted."""
    n = len(scores)
    if k >= n:
        return np.arange(n)
    return np.sort(stable_top(scores, np.arange(n), k))


def segments_from_frames(episode_index: np.ndarray, frame_index: np.ndarray):
    """Contiguous runs of the given frames (the writer's helper; see :mod:`hsr_curate.data.manifest`)."""
    from hsr_curate.data.manifest import segments_from_frames as impl

    return impl(np.asarray(episode_index), np.asarray(frame_index))


def frame_rows(
    episode_index: np.ndarray,
    frame_index: np.ndarray,
    scores: np.ndarray,
    retrieval_set: str,
    subtask: np.ndarray | int = -1,
    weight: np.ndarray | None = None,
    score_kind: str = "none",
) -> pd.DataFrame:
    """Manifest rows for selected frames: one row per contiguous run, mean score (and weight) per run.

    ``subtask`` may be per frame; a run takes the subtask of its first frame. ``score_kind`` names
    what ``scores`` are (``hsr_curate.retrieve.base.SCORE_KINDS``).
    """
    ep = np.asarray(episode_index, dtype=np.int64)
    fr = np.asarray(frame_index, dtype=np.int64)
    if len(ep) == 0:
        cols = ["episode_index", "from_frame", "to_frame", "stage", "subtask", "score", "score_kind"]
        return pd.DataFrame(columns=cols)
    order = np.lexsort((fr, ep))
    ep, fr, sc = ep[order], fr[order], np.asarray(scores, dtype=np.float64)[order]
    sub = (
        np.broadcast_to(np.asarray(subtask), ep.shape)[order]
        if np.ndim(subtask)
        else np.full(len(ep), subtask)
    )
    segs = segments_from_frames(ep, fr)
    starts = np.array([(s.episode_index, s.from_frame) for s in segs], dtype=np.int64)
    # run id of every frame: the last segment that starts at or before it (lexicographic search)
    big = int(fr.max()) + 1 if len(fr) else 1
    big = max(big, int(starts[:, 1].max()) + 1)
    run = np.searchsorted(starts[:, 0] * big + starts[:, 1], ep * big + fr, side="right") - 1
    counts = np.bincount(run, minlength=len(segs))
    first = np.r_[0, np.cumsum(counts)[:-1]]
    df = pd.DataFrame(
        {
            "episode_index": starts[:, 0],
            "from_frame": starts[:, 1],
            "to_frame": [s.to_frame for s in segs],
            "stage": retrieval_set,
            "subtask": sub[first].astype(np.int64),
            "score": np.bincount(run, weights=sc, minlength=len(segs)) / counts,
            "score_kind": score_kind,
        }
    )
    if weight is not None:
        w = np.asarray(weight, dtype=np.float64)[order]
        df["weight"] = np.bincount(run, weights=w, minlength=len(segs)) / counts
    return df


def episode_rows(episodes: pd.DataFrame, retrieval_set: str, **columns) -> pd.DataFrame:
    """Manifest rows for whole episodes (``episodes`` has ``episode_index`` and ``length``)."""
    df = pd.DataFrame(
        {
            "episode_index": episodes["episode_index"].to_numpy(np.int64),
            "from_frame": 0,
            "to_frame": episodes["length"].to_numpy(np.int64),
            "stage": retrieval_set,
        }
    )
    for k, v in columns.items():
        df[k] = v
    return df


def n_frames(rows: pd.DataFrame) -> int:
    return int((rows["to_frame"] - rows["from_frame"]).sum()) if len(rows) else 0
