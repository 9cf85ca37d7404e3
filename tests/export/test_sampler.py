"""Weighted samplers: seeded, the requested co-training ratio, only manifest frames of the source."""

from __future__ import annotations

import hsr_tests_retrieval_fixture as retrieval_fixture  # registered by conftest.py
import numpy as np
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.export import (
    ManifestSampler,
    WeightedFrameSampler,
    cotraining_sampler,
    mixture_weights,
    subset_frame_weights,
)


def test_weighted_sampler_is_seeded_and_sized():
    s = WeightedFrameSampler([1, 0, 3], num_samples=4000, seed=7)
    a, b = list(s), list(WeightedFrameSampler([1, 0, 3], num_samples=4000, seed=7))
    assert len(s) == 4000 and len(a) == 4000 and a == b
    assert list(s) != a  # the next epoch draws differently
    assert 1 not in a  # zero weight is never drawn
    assert abs(np.mean(np.array(a) == 2) - 0.75) < 0.03
    with pytest.raises(HsrError):
        WeightedFrameSampler([0, 0])


def test_cotraining_sampler_hits_the_target_ratio():
    n_target, n_retrieved = 50, 950  # 5% of the frames are target demos
    for ratio in (0.3, 0.5, 0.8):
        idx = np.array(list(cotraining_sampler(n_target, n_retrieved, ratio, num_samples=20_000, seed=1)))
        assert abs(np.mean(idx < n_target) - ratio) < 0.015
    w = mixture_weights(2, 3, 0.4, retrieved_weights=[1, 1, 2])
    assert np.isclose(w[:2].sum(), 0.4) and np.allclose(w[2:], [0.15, 0.15, 0.3])
    with pytest.raises(HsrError):
        mixture_weights(0, 5, 0.5)


def test_cotraining_over_lerobot_datasets_with_a_dataloader(retrieval_out):
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from torch.utils.data import ConcatDataset, DataLoader

    out = retrieval_out["out"]
    target = LeRobotDataset("local/d_lang", root=out / "d_lang")  # stands in for the target demos
    retrieved = LeRobotDataset("local/d_rerank", root=out / "d_rerank")
    weights = subset_frame_weights(out, out / "d_rerank", "rerank")
    assert (
        weights.shape == (33,)
        and weights[:10].tolist() == [1.0] * 10
        and weights[10:18].tolist() == [2.0] * 8
    )
    sampler = cotraining_sampler(len(target), len(retrieved), 0.25, retrieved_weights=weights, num_samples=8)
    batch = next(iter(DataLoader(ConcatDataset([target, retrieved]), batch_size=8, sampler=sampler)))
    assert batch["action"].shape == (8, 7) and isinstance(batch["observation.state"], torch.Tensor)


def test_manifest_sampler_draws_only_manifest_frames_by_weight(retrieval_out):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hsr_curate.data import open_dataset

    eps = open_dataset(retrieval_out["prior"]).episodes
    s = ManifestSampler.from_manifest(retrieval_out["out"], eps, stage="rerank", num_samples=30_000, seed=3)
    idx = np.array(list(s))
    assert len(s) == 30_000 and len(idx) == 30_000
    start = eps.set_index("episode_index")["from_index"]
    ranges = [(start[e] + a, start[e] + b, w) for e, a, b, _, w in retrieval_fixture.RERANK]
    inside = np.zeros(idx.size, dtype=bool)
    for lo, hi, _ in ranges:
        inside |= (idx >= lo) & (idx < hi)
    assert inside.all()
    assert np.unique(idx).size == sum(hi - lo for lo, hi, _ in ranges)  # every manifest frame reachable
    mass = np.array([w * (hi - lo) for lo, hi, w in ranges])
    got = np.array([np.mean((idx >= lo) & (idx < hi)) for lo, hi, _ in ranges])
    assert np.allclose(got, mass / mass.sum(), atol=0.015)
    # the drawn indices address the source dataset itself: the frames come back from lerobot
    prior = LeRobotDataset("local/prior", root=retrieval_out["prior"])
    for i in idx[:5]:
        item = prior[int(i)]
        e, f = int(item["episode_index"]), int(item["frame_index"])
        assert any(ep == e and a <= f < b for ep, a, b, _, _ in retrieval_fixture.RERANK)
