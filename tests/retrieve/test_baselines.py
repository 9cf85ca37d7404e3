import numpy as np

from hsr_curate.retrieve.baselines.iwr import kde_logpdf, log_importance_weights
from hsr_curate.retrieve.baselines.strap import pad_episodes, split_demo, subsequence_dtw


def naive_sdtw(q, r):
    n, m = len(q), len(r)
    c = np.sqrt(((q[:, None] - r[None]) ** 2).sum(-1))
    D = np.full((n, m), np.inf)
    S = np.zeros((n, m), int)
    D[0] = c[0]
    S[0] = np.arange(m)
    for i in range(1, n):
        for j in range(m):
            cands = [(D[i - 1, j], S[i - 1, j])]
            if j:
                cands += [(D[i - 1, j - 1], S[i - 1, j - 1]), (D[i, j - 1], S[i, j - 1])]
            best = min(cands, key=lambda t: t[0])
            D[i, j], S[i, j] = c[i, j] + best[0], best[1]
    end = int(D[-1].argmin())
    return D[-1, end], S[-1, end], end + 1


def test_subsequence_dtw_equals_naive_dp():
    rng = np.random.default_rng(0)
    refs = [rng.normal(size=(L, 3)).astype(np.float32) for L in (17, 30, 9)]
    z = np.concatenate(refs)
    ep = np.repeat(np.arange(3), [len(r) for r in refs])
    fr = np.concatenate([np.arange(len(r)) for r in refs])
    padded, lengths, ids, _, _ = pad_episodes(z, ep, fr)
    q = refs[1][10:18] + 0.01 * rng.normal(size=(8, 3)).astype(np.float32)
    cost, start, end = subsequence_dtw(q, padded, lengths)
    for e in range(3):
        c, s, t = naive_sdtw(q, refs[e])
        assert abs(cost[e] - c) < 1e-3 and (start[e], end[e]) == (s, t)
    assert (start[1], end[1]) == (10, 18)


def test_split_demo_at_gripper_events():
    g = np.r_[-np.ones(20), np.ones(15), -np.ones(3), -np.ones(12)]
    assert split_demo(g) == [(0, 20), (20, 35), (35, 50)]
    assert split_demo(np.ones(5)) == [(0, 5)]


def test_kde_and_importance_weights():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 2))
    x = rng.normal(size=(7, 2))
    h = 0.5
    direct = np.log(np.mean(np.exp(-((x[:, None] - pts[None]) ** 2).sum(-1) / (2 * h * h)), 1)) - np.log(
        2 * np.pi * h * h
    )
    np.testing.assert_allclose(kde_logpdf(x, pts, h), direct, rtol=1e-8)
    prior = rng.normal(size=(2000, 2))
    target = rng.normal(size=(100, 2)) * 0.2 + 2.0
    logw = log_importance_weights(np.array([[2.0, 2.0], [-2.0, -2.0]]), target, prior)
    assert logw[0] > logw[1]
