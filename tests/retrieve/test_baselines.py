import numpy as np

from hsr_curate.retrieve.baselines.iwr import kde_logpdf, log_importance_weights
from hsr_curate.retrieve.baselines.strap import pad_episodes, segment_demo, subsequence_dtw


def naive_sdtw(q, r):
    """STRAP's subsequence DTW, cell by cell: steps (1, 1) and (1, 2), free start and end."""
    n, m = len(q), len(r)
    c = np.sqrt(((q[:, None] - r[None]) ** 2).sum(-1))
    D = np.full((n, m), np.inf)
    S = np.zeros((n, m), int)
    D[0] = c[0]
    S[0] = np.arange(m)
    for i in range(1, n):
        for j in range(m):
            cands = [(D[i - 1, j - k], S[i - 1, j - k]) for k in (1, 2) if j - k >= 0]
            if cands:
                best = min(cands, key=lambda t: t[0])  # first (one-frame step) wins ties
                D[i, j], S[i, j] = c[i, j] + best[0], best[1]
    end = int(D[-1].argmin())
    return D[-1, end], S[-1, end], end + 1


def test_subsequence_dtw_equals_naive_dp():
    rng = np.random.default_rng(0)
    refs = [rng.normal(size=(L, 3)).astype(np.float32) for L in (17, 30, 9, 5)]
    z = np.concatenate(refs)
    ep = np.repeat(np.arange(len(refs)), [len(r) for r in refs])
    fr = np.concatenate([np.arange(len(r)) for r in refs])
    padded, lengths, ids, _, _ = pad_episodes(z, ep, fr)
    q = refs[1][10:18] + 0.01 * rng.normal(size=(8, 3)).astype(np.float32)
    cost, start, end = subsequence_dtw(q, padded, lengths)
    for e in range(3):
        c, s, t = naive_sdtw(q, refs[e])
        assert abs(cost[e] - c) < 1e-3 and (start[e], end[e]) == (s, t)
    assert (start[1], end[1]) == (10, 18)
    assert not np.isfinite(cost[3])  # a prior episode shorter than the segment cannot match
    # a twice-as-slow prior episode still matches the whole segment (the (1, 2) step)
    slow = np.repeat(refs[1][10:18], 2, axis=0)
    padded2, lengths2, _, _, _ = pad_episodes(slow, np.zeros(len(slow), int), np.arange(len(slow)))
    c2, s2, e2 = subsequence_dtw(refs[1][10:18], padded2, lengths2)
    assert c2[0] < 1e-2 and e2[0] - s2[0] >= 12  # a (1, 1)-only path would cover 8 frames


def _scripted_eef(moves, stops, step=0.02):
    """A trajectory that moves ``moves[i]`` frames then holds still ``stops[i]`` frames."""
    pos, out = np.zeros(3), []
    for m, s in zip(moves, stops, strict=True):
        for _ in range(m):
            pos = pos + [step, 0.0, 0.0]
            out.append(pos.copy())
        out += [pos.copy()] * s
    return np.array(out)


def test_strap_segments_cut_at_the_known_stops():
    # 30 moving frames, a 5-frame stop, 40 moving, 5 stopped, 25 moving (20 fps, 0.4 units/s while moving)
    eef = _scripted_eef([30, 40, 25], [5, 5, 0])
    segs = segment_demo(eef, fps=20, stop_speed=0.1, min_length=20)
    # the arm reaches each stop at frames 29 and 74 (its speed to the next frame is zero there): a
    # segment ends on that frame, and the rest of the stop starts the next segment
    assert segs == [(0, 30), (30, 75), (75, 105)]
    # a stop too early for the minimum length merges forward; a short tail merges backward
    assert segment_demo(_scripted_eef([8, 50], [5, 0]), 20, 0.1, 20) == [(0, 63)]
    assert segment_demo(_scripted_eef([40, 6], [5, 0]), 20, 0.1, 20) == [(0, 51)]
    # no stop at all: one segment
    assert segment_demo(_scripted_eef([50], [0]), 20, 0.1, 20) == [(0, 50)]
    # speed is per second: 0.006 per frame at 20 fps (0.12/s) is moving, 0.004 (0.08/s) is stopped,
    # and a demo that never exceeds the stop speed is cut every minimum length
    assert segment_demo(_scripted_eef([30, 30], [5, 0], step=0.006), 20, 0.1, 20) == [(0, 30), (30, 65)]
    assert segment_demo(_scripted_eef([30, 30], [5, 0], step=0.006), 10, 0.1, 20) == [
        (0, 20),
        (20, 40),
        (40, 65),
    ]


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


def test_the_baseline_defaults_in_docs_are_the_configs():
    """docs/BASELINES.md lists each baseline's defaults as ``name=value``; each one that is a
    RetrieveConfig or VisionConfig field must be that field's default (the flow VAE's epochs had
    drifted: the docs said 10, the config trains 5)."""
    import re
    from pathlib import Path

    import yaml

    from hsr_curate.config import RetrieveConfig, VisionConfig, config_default

    text = (Path(__file__).parents[2] / "docs" / "BASELINES.md").read_text()
    blocks = re.findall(r"\*\*Defaults:\*\*(.*?)(?:\n\n|\n- \*\*|\n#)", text, flags=re.S)
    checked = 0
    for block in blocks:
        for name, value in re.findall(r"`([a-z_]+)=([^`]+)`", block):
            cls = RetrieveConfig if name in RetrieveConfig.model_fields else VisionConfig
            if name not in cls.model_fields:
                continue
            default = config_default(cls, name)
            doc = yaml.safe_load(value) if value != "None" else None
            if isinstance(doc, str) and re.fullmatch(r"[0-9.]+e-?[0-9]+", doc):  # YAML 1.1: 1e-4 is a str
                doc = float(doc)
            if isinstance(default, tuple):
                default = list(default)
            assert doc == default, f"docs/BASELINES.md: {name}={value}, config default {default!r}"
            checked += 1
    assert checked >= 15, checked
