"""STRAP (Memmel et al. 2025): sub-trajectory retrieval by subsequence DTW, as published.

1. Each target demo is cut where the end-effector stops: a cut follows every frame whose L1 speed
   (``strap_eef_dims`` of the state, per second) is below ``strap_stop_speed`` — STRAP's 5e-3 per
   step at LIBERO's 20 Hz, 0.1/s — and pieces shorter than ``strap_min_length`` (20) are merged
   into the next piece (the last one into the previous), STRAP's ``merge_short_segments``.
2. Every segment is matched against every prior episode with subsequence DTW: free start and end in
   the prior episode, STRAP's step sizes (1, 1) and (1, 2) (each segment frame advances the prior
   episode by one or two frames), Euclidean frame cost, cost summed along the path.
3. Per segment the ``K // n_segments`` cheapest matches are kept (at least one; K = ``strap_top_k``,
   100): STRAP's top-K split evenly over the target's sub-trajectories.
4. Overlapping matches are merged into frame ranges; a frame keeps its best match's score
   (−cost per segment frame). STRAP stores each match as its own demo, so overlaps count twice there.

Features: the behaviour VAE's latents (default) or ``--strap-features images`` (an image VAE trained
on the prior's frames: STRAP uses DINOv2, which cannot load offline). With a frame budget
(``--budget rerank|matched`` or ``budget_frames``) matches are taken round-robin over segments —
each segment's best, then each one's second best, … — until the budget is covered.

The DP ``D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j-2])`` is vectorised over all prior episodes
(padded, in memory-bounded blocks) and along j; the only Python loop is over the segment's frames.
"""

from __future__ import annotations

import numpy as np

from hsr_curate.config import RetrieveConfig
from hsr_curate.retrieve.base import BEHAVIOUR_FIELDS, VISION_FIELDS, RetrievalContext, Selection
from hsr_curate.retrieve.baselines.br import BEHAVIOUR_FEATURES
from hsr_curate.retrieve.frames import frame_rows
from hsr_curate.retrieve.hsr import baseline_budget, budget_reads

BLOCK_CELLS = 1 << 22  # episodes × frames per DTW block (bounds the [E, L] cost buffers)


def segment_demo(eef: np.ndarray, fps: float, stop_speed: float, min_length: int) -> list[tuple[int, int]]:
    """[start, end) segments of one demo, cut after the frames where the end-effector stops."""
    eef = np.asarray(eef, np.float64)
    n = len(eef)
    if n == 0:
        return []
    speed = np.abs(np.diff(eef, axis=0)).sum(1) * fps
    pieces, start = [], 0
    for stop in np.flatnonzero(speed < stop_speed):
        pieces.append((start, int(stop) + 1))
        start = int(stop) + 1
    if start < n:
        pieces.append((start, n))
    merged: list[tuple[int, int]] = []
    cur = pieces[0]
    for p in pieces[1:]:
        if cur[1] - cur[0] < min_length:
            cur = (cur[0], p[1])
        else:
            merged.append(cur)
            cur = p
    if cur[1] - cur[0] < min_length and merged:
        merged[-1] = (merged[-1][0], cur[1])
    else:
        merged.append(cur)
    return merged


def pad_episodes(z: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray):
    """Prior features as [E, L, d] (episodes by frame order), lengths, episode ids, flat order, offsets."""
    order = np.lexsort((frame_index, episode_index))
    ep = episode_index[order]
    ids, starts, lengths = np.unique(ep, return_index=True, return_counts=True)
    L = int(lengths.max()) if len(lengths) else 0
    col = np.arange(len(ep)) - np.repeat(starts, lengths)
    row = np.repeat(np.arange(len(ids)), lengths)
    refs = np.zeros((len(ids), L, z.shape[1]), np.float32)
    refs[row, col] = z[order]
    return refs, lengths, ids, order, starts


def _shift(a: np.ndarray, k: int, fill) -> np.ndarray:
    out = np.full_like(a, fill)
    out[:, k:] = a[:, :-k]
    return out


def _sdtw_block(query: np.ndarray, refs: np.ndarray, lengths: np.ndarray):
    E, L, _ = refs.shape
    valid = np.arange(L)[None, :] < lengths[:, None]
    r2 = (refs.astype(np.float64) ** 2).sum(-1)

    def row_cost(q: np.ndarray) -> np.ndarray:
        c = np.sqrt(np.maximum(r2 - 2 * (refs @ q.astype(np.float32)) + float(q @ q), 0))
        return np.where(valid, c, np.inf)

    D = row_cost(query[0])
    start = np.broadcast_to(np.arange(L), (E, L)).copy()
    for i in range(1, len(query)):
        d1, d2 = _shift(D, 1, np.inf), _shift(D, 2, np.inf)
        diag = d1 <= d2  # ties take the one-frame step, as STRAP's backtracking does
        start = np.where(diag, _shift(start, 1, 0), _shift(start, 2, 0))
        D = row_cost(query[i]) + np.where(diag, d1, d2)
    end = D.argmin(1)
    rows = np.arange(E)
    return D[rows, end], start[rows, end], end + 1


def subsequence_dtw(query: np.ndarray, refs: np.ndarray, lengths: np.ndarray):
    """Best subsequence match of ``query`` [n, d] in each padded ref [E, L, d].

    Returns (cost [E] summed along the path, inf where the episode is too short; start [E];
    end [E], exclusive).
    """
    E, L = refs.shape[:2]
    if E == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    step = max(1, BLOCK_CELLS // max(1, L))
    parts = [_sdtw_block(query, refs[a : a + step], lengths[a : a + step]) for a in range(0, E, step)]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _features(ctx: RetrievalContext):
    """(prior latents, target latents, description) for ``strap_features``."""
    if ctx.cfg.strap_features == "images":
        v = ctx.vision("image")
        return ctx.in_pool(v.prior_shards.latents()), v.target_z, v.describe()
    return ctx.prior_latents, ctx.target_latents, BEHAVIOUR_FEATURES


class STRAP:
    name = "strap"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        features = VISION_FIELDS if cfg.strap_features == "images" else BEHAVIOUR_FIELDS
        segments = ("strap_eef_dims", "strap_stop_speed", "strap_min_length", "strap_features")
        return (*budget_reads(cfg, ("strap_top_k",)), *segments, *features)

    def select(self, ctx: RetrievalContext) -> Selection:
        cfg = ctx.cfg
        budget, basis = baseline_budget(ctx)
        lat, zt, features = _features(ctx)
        refs, lengths, ids, order, starts = pad_episodes(lat.z, lat.episode_index, lat.frame_index)
        demos = ctx.demos
        dims = list(cfg.strap_eef_dims)
        matches = []  # (rank within segment, cost per segment frame, prior episode row, start, end)
        n_seg = 0
        for ep in np.unique(demos.episode_index):
            sel = np.flatnonzero(demos.episode_index == ep)
            sel = sel[np.argsort(demos.frame_index[sel])]
            eef = demos.state[sel][:, dims]
            for a, b in segment_demo(eef, ctx.prior.fps, cfg.strap_stop_speed, cfg.strap_min_length):
                cost, s, e = subsequence_dtw(zt[sel[a:b]], refs, lengths)
                ok = np.flatnonzero(np.isfinite(cost))
                ranked = ok[np.argsort(cost[ok], kind="stable")]
                matches += [(r, cost[k] / (b - a), k, s[k], e[k]) for r, k in enumerate(ranked)]
                n_seg += 1
        per_segment = max(1, cfg.strap_top_k // max(1, n_seg))
        if budget is None:
            chosen = sorted((m for m in matches if m[0] < per_segment), key=lambda m: m[1])
        else:
            chosen = sorted(matches, key=lambda m: (m[0], m[1]))
        covered = np.zeros(len(lat), bool)
        score = np.full(len(lat), -np.inf)
        used = matched_frames = total = 0
        for _, c, k, s, e in chosen:
            if budget is not None and total >= budget:
                break
            lo, hi = starts[k] + s, starts[k] + e
            new = np.flatnonzero(~covered[lo:hi])
            if budget is not None and total + len(new) > budget:  # cut the last match at the budget
                new = new[: budget - total]
                hi = lo + int(new[-1]) + 1
            score[lo:hi] = np.maximum(score[lo:hi], -c)
            covered[lo:hi] = True
            total += len(new)
            used += 1
            matched_frames += int(hi - lo)
        keep_sorted = np.flatnonzero(covered)
        keep = order[keep_sorted]
        rows = frame_rows(
            lat.episode_index[keep], lat.frame_index[keep], score[keep_sorted], "strap", score_kind="neg_dtw"
        )
        stats = {
            "budget_frames": int(len(keep)),
            "budget_basis": basis,
            "top_k": cfg.strap_top_k if budget is None else None,
            "matches_per_segment": per_segment if budget is None else None,
            "target_segments": n_seg,
            "matches_used": used,
            "overlap_frames_merged": matched_frames - int(len(keep)),
            "features": features,
        }
        return Selection(rows, stats)
