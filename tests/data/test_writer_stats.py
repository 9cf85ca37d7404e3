"""Our per-episode stats keep lerobot's format (keys, shapes, count) with exact quantiles."""

from __future__ import annotations

import numpy as np
import pytest
from lerobot.datasets.compute_stats import DEFAULT_QUANTILES, get_feature_stats

from hsr_curate.data.writer_stats import feature_stats, uint8_image_stats, vector_stats

RNG = np.random.default_rng(0)


@pytest.mark.parametrize(
    "array, axis, keepdims",
    [
        (RNG.normal(size=(40, 7)).astype(np.float32), 0, False),
        (np.arange(30, dtype=np.int64), 0, True),
        (RNG.normal(size=(1, 4)), 0, False),
        (RNG.integers(0, 256, (5, 3, 16, 16)).astype(np.uint8), (0, 2, 3), True),
    ],
    ids=["vector", "scalar", "one-frame", "image"],
)
def test_feature_stats_matches_lerobot_format(array, axis, keepdims):
    ours, theirs = feature_stats(array, axis, keepdims), get_feature_stats(array, axis, keepdims)
    assert ours.keys() == theirs.keys()
    for k in theirs:
        assert ours[k].shape == theirs[k].shape, k
    for k in ("min", "max", "mean", "std", "count"):
        np.testing.assert_allclose(ours[k], theirs[k], rtol=1e-4, atol=1e-5)
    if array.ndim <= 2:
        want = np.quantile(array.reshape(len(array), -1).astype(np.float64), DEFAULT_QUANTILES, axis=0)
        got = np.stack([ours[f"q{int(q * 100):02d}"].ravel() for q in DEFAULT_QUANTILES])
        np.testing.assert_allclose(got, want)


@pytest.mark.parametrize("shape", [(1, 3, 8, 8), (15, 3, 32, 32)])
def test_uint8_image_stats_equal_float_path(shape):
    imgs = RNG.integers(0, 200, shape).astype(np.uint8)
    ref = {
        k: v if k == "count" else np.squeeze(v, 0) for k, v in feature_stats(imgs, (0, 2, 3), True).items()
    }
    ours = uint8_image_stats(imgs)
    assert ours.keys() == ref.keys()
    for k in ref:
        np.testing.assert_allclose(ours[k], ref[k], atol=1e-9)


def test_vector_stats_equal_per_feature_stats():
    arrays = {
        "action": RNG.normal(size=(15, 7)).astype(np.float32),
        "index": np.arange(15, dtype=np.int64),
        "grid": RNG.normal(size=(15, 2, 3)),
    }
    together = vector_stats(arrays)
    for key, a in arrays.items():
        alone = feature_stats(a, 0, a.ndim == 1)
        assert together[key].keys() == alone.keys()
        for s in alone:
            assert together[key][s].shape == alone[s].shape
            np.testing.assert_allclose(together[key][s], alone[s])
