"""Flat is exact, IVF keeps recall@10 >= 0.95 on clustered data, auto picks by size, builds are seeded."""

from __future__ import annotations

import numpy as np
import pytest

from hsr_curate.scale import index as index_mod
from hsr_curate.scale.index import build_index, recall_at_k


def _clustered(n: int, d: int = 64, clusters: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cen = rng.standard_normal((clusters, d), dtype=np.float32)
    cen /= np.linalg.norm(cen, axis=1, keepdims=True)
    x = cen[rng.integers(0, clusters, n)] + rng.standard_normal((n, d), dtype=np.float32) / np.sqrt(d)
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    x = _clustered(40_050)
    return x[:40_000], x[40_000:]


def test_flat_equals_bruteforce():
    x = _clustered(2_000, d=32)
    q = _clustered(7, d=32, seed=1)
    sim, idx = build_index(x, "flat").search(q, 15)
    full = q @ x.T
    ref = np.argsort(-full, axis=1, kind="stable")[:, :15]
    assert idx.dtype == np.int64 and sim.dtype == np.float32 and idx.shape == (7, 15)
    np.testing.assert_allclose(sim, np.take_along_axis(full, ref, axis=1), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.sort(idx, axis=1), np.sort(ref, axis=1))


def test_ivf_recall(data):
    x, q = data
    ivf = build_index(x, "ivf")
    assert ivf.kind == "ivf"
    exact = build_index(x, "flat").search(q, 10)[1]
    sim, idx = ivf.search(q, 10)
    r = recall_at_k(idx, exact)
    assert r >= 0.95, f"IVF recall@10 {r:.4f} (nlist={ivf.nlist}, nprobe={ivf.nprobe})"
    np.testing.assert_allclose(sim, np.einsum("qd,qkd->qk", q, x[idx]), atol=1e-5)  # exact cosines


def test_ivfpq_reranked_similarities_are_exact(data):
    x, q = data
    pq = build_index(x[:20_000], "ivfpq")
    sim, idx = pq.search(q, 10)
    assert pq.kind == "ivfpq" and (idx >= 0).all()
    np.testing.assert_allclose(sim, np.einsum("qd,qkd->qk", q, x[idx]), atol=1e-5)
    exact = build_index(x[:20_000], "flat").search(q, 10)[1]
    assert recall_at_k(idx, exact) >= 0.9


def test_auto_picks_by_size(monkeypatch):
    x = _clustered(5_000)
    assert build_index(x).kind == "flat"
    monkeypatch.setattr(index_mod, "IVF_MIN_ROWS", 1_000)
    assert build_index(x).kind == "ivf"
    assert build_index(x[:1_000]).kind == "flat"


def test_deterministic_for_a_seed(data):
    x, q = data
    x = x[:20_000]
    a, b = build_index(x, "ivf", seed=3).search(q, 20), build_index(x, "ivf", seed=3).search(q, 20)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("kind", ["flat", "ivf"])
def test_k_larger_than_n_pads(kind):
    x = _clustered(500, d=16, clusters=5)
    q = x[:3]
    opts = {"nlist": 8, "nprobe": 1} if kind == "ivf" else {}
    sim, idx = build_index(x, kind, **opts).search(q, 600)
    assert idx.shape == (3, 600)
    assert (idx[:, 500:] == -1).all()
    assert all(sorted(r[:500]) == list(range(500)) for r in idx)  # every row once, ivf included
    assert (np.diff(sim[:, :500], axis=1) <= 1e-6).all()


def test_recall_at_k():
    assert recall_at_k(np.array([[1, 2, 3]]), np.array([[3, 2, 9]])) == pytest.approx(2 / 3)
    assert recall_at_k(np.array([[1, -1]]), np.array([[1, -1]])) == 1.0
