"""STRAP (Memmel et al. 2024): sub-trajectory retrieval by subsequence DTW.

Target demos are cut into sub-trajectories at gripper events (the sign of the action's last, gripper
dimension flips: reach / grasp-transport / release phases), short pieces merged into their
neighbour. Each piece is matched against every prior episode with subsequence DTW (free start and
end in the prior episode) over per-frame features; matches are taken cheapest-first (cost per query
frame) until the frame budget is covered, overlapping matches counted once and the last match cut
at the budget.

Features: STRAP uses DINOv2 image embeddings; no vision foundation model can be loaded offline here,
so the frame features are the behaviour VAE's latents (the same features BR/IWR/HSR use). Budget:
HSR's frame count on the same target (``budget_frames`` overrides).

The DTW recurrence ``D[i,j] = c[i,j] + min(D[i-1,j-1], D[i-1,j], D[i,j-1])`` is vectorised over
all prior episodes at once and along j by the identity ``D[i,j] = S_j + min_{k≤j}(a_k − S_{k-1})``
(``S`` the prefix sum of row i's costs, ``a_k = min(D[i-1,k-1], D[i-1,k])``), a cumulative minimum:
the only Python loop is over the query's frames.
"""

from __future__ import annotations

import numpy as np

from hsr_curate.retrieve.base import RetrievalContext, Selection
from hsr_curate.retrieve.frames import frame_rows
from hsr_curate.retrieve.hsr import hsr_frame_budget

MIN_PIECE = 8  # frames; shorter pieces join their neighbour
PAD_COST = 1e6


def split_demo(gripper: np.ndarray, min_len: int = MIN_PIECE) -> list[tuple[int, int]]:
    """[start, end) pieces of one demo, cut where the gripper command changes sign."""
    g = np.sign(np.asarray(gripper, np.float64))
    cuts = [0, *(np.flatnonzero(g[1:] != g[:-1]) + 1).tolist(), len(g)]
    pieces: list[list[int]] = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if pieces and (b - a < min_len or pieces[-1][1] - pieces[-1][0] < min_len):
            pieces[-1][1] = b
        else:
            pieces.append([a, b])
    return [(a, b) for a, b in pieces if b > a]


def pad_episodes(z: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray):
    """Prior latents as [E, L, d] (episodes by frame order), lengths, episode ids, flat order."""
    order = np.lexsort((frame_index, episode_index))
    ep = episode_index[order]
    ids, starts, lengths = np.unique(ep, return_index=True, return_counts=True)
    L = int(lengths.max())
    col = np.arange(len(ep)) - np.repeat(starts, lengths)
    row = np.repeat(np.arange(len(ids)), lengths)
    refs = np.zeros((len(ids), L, z.shape[1]), np.float32)
    refs[row, col] = z[order]
    return refs, lengths, ids, order, starts


def subsequence_dtw(query: np.ndarray, refs: np.ndarray, lengths: np.ndarray):
    """Best subsequence match of ``query`` [n, d] in each padded ref [E, L, d].

    Returns (cost [E] summed along the path, start [E], end [E] exclusive), Euclidean frame cost.
    """
    E, L, _ = refs.shape
    valid = np.arange(L)[None, :] < lengths[:, None]
    r2 = (refs.astype(np.float64) ** 2).sum(-1)

    def row_cost(q: np.ndarray) -> np.ndarray:
        c = np.sqrt(np.maximum(r2 - 2 * refs @ q.astype(np.float32) + float(q @ q), 0))
        return np.where(valid, c, PAD_COST)

    cols = np.broadcast_to(np.arange(L), (E, L))
    D = row_cost(query[0])
    start = cols.copy()
    inf_col = np.full((E, 1), np.inf)
    for i in range(1, len(query)):
        c = row_cost(query[i])
        diag = np.concatenate([inf_col, D[:, :-1]], axis=1)
        take_diag = diag <= D
        a = np.where(take_diag, diag, D)
        a_start = np.where(take_diag, np.concatenate([start[:, :1], start[:, :-1]], axis=1), start)
        S = np.cumsum(c, axis=1)
        v = a - (S - c)
        m = np.minimum.accumulate(v, axis=1)
        arg = np.maximum.accumulate(np.where(v == m, cols, 0), axis=1)
        D = S + m
        start = np.take_along_axis(a_start, arg, axis=1)
    D = np.where(valid, D, np.inf)
    end = D.argmin(1)
    rows = np.arange(E)
    return D[rows, end], start[rows, end], end + 1


class STRAP:
    name = "strap"
    decomposes = False
    two_stage = False

    def select(self, ctx: RetrievalContext) -> Selection:
        budget, basis = hsr_frame_budget(ctx)
        lat = ctx.prior_latents
        refs, lengths, ids, order, starts = pad_episodes(lat.z, lat.episode_index, lat.frame_index)
        demos, zt = ctx.demos, ctx.target_latents
        costs, ep_rows, s_all, e_all, q_all = [], [], [], [], []
        n_pieces = 0
        for ep in np.unique(demos.episode_index):
            sel = np.flatnonzero(demos.episode_index == ep)
            sel = sel[np.argsort(demos.frame_index[sel])]
            for a, b in split_demo(demos.action[sel, -1]):
                cost, s, e = subsequence_dtw(zt[sel[a:b]], refs, lengths)
                costs.append(cost / (b - a))
                ep_rows.append(np.arange(len(ids)))
                s_all.append(s)
                e_all.append(e)
                q_all.append(np.full(len(ids), n_pieces))
                n_pieces += 1
        cost, er, s, e, q = (np.concatenate(x) for x in (costs, ep_rows, s_all, e_all, q_all))
        # cheapest matches first until the budget is covered; a frame keeps its best match's score
        flat_start = starts  # offset of each episode in the episode-sorted flat frame order
        covered = np.zeros(len(lat), bool)
        score = np.full(len(lat), -np.inf)
        total = 0
        used = 0
        for k in np.argsort(cost, kind="stable"):
            if total >= budget:
                break
            lo, hi = flat_start[er[k]] + s[k], flat_start[er[k]] + e[k]
            new = ~covered[lo:hi]
            if not new.any():
                continue
            while total + int(new.sum()) > budget:  # cut the last match at the budget
                hi -= 1
                new = ~covered[lo:hi]
            score[lo:hi][new] = -cost[k]
            covered[lo:hi] = True
            total += int(new.sum())
            used += 1
        keep_sorted = np.flatnonzero(covered)
        keep = order[keep_sorted]
        rows = frame_rows(lat.episode_index[keep], lat.frame_index[keep], score[keep_sorted], "lang")
        stats = {
            "budget_frames": budget,
            "budget_basis": basis,
            "target_pieces": n_pieces,
            "matches_used": used,
            "features": "behaviour VAE latent",
        }
        return Selection(rows, stats)
