"""Frame features, camera decoding (image and video dtypes) and the image-based baselines (FR, STRAP).

The datasets here draw a textured block that slides in a direction set by the task, so optical
flow alone tells the tasks apart: Flow Retrieval must retrieve the prior episodes whose block moves
like the target's, from PNG frames in parquet and from AV1 video alike (LeRobot LIBERO layout).
"""

from __future__ import annotations

import numpy as np
import pytest
from _retrieve_helpers import fast_cfg

from hsr_curate.data import make_synthetic_dataset, open_dataset
from hsr_curate.latent.vision import flow_features, future_rows, image_features
from hsr_curate.retrieve.pipeline import retrieve
from hsr_curate.scale.cameras import camera_spec, read_frames
from hsr_curate.scale.shards import plan_shards, source_urls

DIRECTIONS = {"slide the block right": (1, 0), "slide the block left": (-1, 0), "lift the block": (0, -1)}
TARGET = "slide the block right and stop"


def sliding_block(episode: int, frame: int, task: str, shape) -> np.ndarray:
    """A textured block on a dim noisy background, moving 1.5 px per frame in the task's direction."""
    h, w, _ = shape
    dx, dy = DIRECTIONS.get(task, (1, 0))
    rng = np.random.default_rng(episode)
    img = np.full(shape, 40, np.uint8) + rng.integers(0, 30, size=shape, dtype=np.uint8)
    x0 = int(w / 2 - 8 + dx * (1.5 * frame - 15)) + int(rng.integers(-3, 4))
    y0 = int(h / 2 - 8 + dy * (1.5 * frame - 15)) + int(rng.integers(-3, 4))
    block = np.repeat(
        np.random.default_rng(7).integers(120, 256, size=(16, 16, 1), dtype=np.uint8), 3, axis=2
    )
    ys, xs = slice(max(0, y0), min(h, y0 + 16)), slice(max(0, x0), min(w, x0 + 16))
    img[ys, xs] = block[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0]
    return img


@pytest.fixture(scope="module", params=["image", "video"])
def sliding(request, tmp_path_factory):
    video = request.param == "video"
    root = tmp_path_factory.mktemp(f"sliding_{request.param}")
    kw = dict(image_shape=(64, 64, 3), video=video, image_fn=sliding_block, length=30)
    prior = make_synthetic_dataset(root / "prior", n_episodes=9, tasks=tuple(DIRECTIONS), **kw)
    target = make_synthetic_dataset(root / "target", n_episodes=2, tasks=(TARGET,), seed=1, **kw)
    return {"prior": prior, "target": target, "dtype": request.param}


def test_future_rows_stay_inside_the_episode():
    ep = np.array([0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(future_rows(ep, np.arange(7), 2), [2, 3, 3, 3, 6, 6, 6])
    np.testing.assert_array_equal(future_rows(ep, np.array([1, 5]), 10), [3, 6])


def test_flow_features_see_the_motion():
    frames = np.stack([sliding_block(0, t, "slide the block right", (64, 64, 3)) for t in range(12)])
    up = np.stack([sliding_block(0, t, "lift the block", (64, 64, 3)) for t in range(12)])
    ep = np.zeros(12, int)
    right = flow_features(ep, frames, np.arange(12), 4).reshape(12, 2, 16, 16)
    lift = flow_features(ep, up, np.arange(12), 4).reshape(12, 2, 16, 16)
    assert right[:8, 0].sum() > 0 and abs(right[:8, 1].sum()) < right[:8, 0].sum() / 2
    assert lift[:8, 1].sum() < 0  # image y grows downwards: lifting is negative flow
    assert not right[-1].any()  # an episode's final frame pairs with itself
    farneback = flow_features(ep, frames, np.arange(12), 4, method="farneback").reshape(12, 2, 16, 16)
    assert farneback[:8, 0].sum() > 0
    img = image_features(frames, 16)
    assert img.shape == (12, 3 * 16 * 16) and img.min() >= 0 and img.max() <= 1


def test_camera_frames_decode_from_the_shard(sliding):
    src = open_dataset(sliding["prior"])
    spec = camera_spec(src)
    assert spec.key == "observation.images.image" and spec.dtype == sliding["dtype"]
    (shard,) = plan_shards(source_urls(src))
    idx, ep, fr, frames = read_frames(spec, shard, 64)
    assert frames.shape == (270, 64, 64, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(idx, np.arange(270))
    expect = np.stack(
        [
            sliding_block(int(e), int(f), src.episodes.task[int(e)], (64, 64, 3))
            for e, f in zip(ep, fr, strict=True)
        ]
    )
    err = np.abs(frames.astype(int) - expect).mean()
    assert err < (1 if sliding["dtype"] == "image" else 12), err  # PNG is lossless, AV1 is not
    small = read_frames(spec, shard, 32)[3]
    assert small.shape == (270, 32, 32, 3)


def _precision(out, prior) -> float:
    import pandas as pd

    rows = pd.read_parquet(out / "manifest.parquet")
    tasks = open_dataset(prior).episodes.set_index("episode_index")["task"]
    frames = rows.to_frame - rows.from_frame
    return float(
        frames[tasks.loc[rows.episode_index].to_numpy() == "slide the block right"].sum() / frames.sum()
    )


def test_flow_retrieval_finds_the_same_motion(sliding, tmp_path):
    cfg = fast_cfg(method="flow", flow_fraction=0.2, no_copy=True)
    res = retrieve(sliding["prior"], sliding["target"], tmp_path / "fr", cfg=cfg).tasks[0]
    assert res["stages"]["flow"]["frames"] == round(0.2 * 270)
    assert "optical flow" in res["method_stats"]["features"] and "GMFlow" in res["method_stats"]["features"]
    fr = _precision(tmp_path / "fr", sliding["prior"])
    random = [
        _precision(out, sliding["prior"])
        for seed in range(3)
        for out in [tmp_path / f"random{seed}"]
        if retrieve(
            sliding["prior"], sliding["target"], out, cfg=fast_cfg(method="random", seed=seed, no_copy=True)
        )
    ]
    assert fr > 0.8 and fr > max(random) + 0.3, (fr, random)  # a third of the prior slides right
    card = (tmp_path / "fr" / "README.d_lang.md").read_text()
    assert "optical flow" in card
    # latents are cached per shard: a second run encodes nothing and retrieves the same frames
    again = retrieve(sliding["prior"], sliding["target"], tmp_path / "fr2", cfg=cfg).tasks[0]
    assert again["stages"] == res["stages"]


def test_strap_image_features(sliding, tmp_path):
    cfg = fast_cfg(method="strap", strap_features="images", strap_top_k=6, no_copy=True)
    res = retrieve(sliding["prior"], sliding["target"], tmp_path / "st", cfg=cfg).tasks[0]
    stats = res["method_stats"]
    assert "image VAE" in stats["features"] and stats["matches_used"] >= 2
    assert _precision(tmp_path / "st", sliding["prior"]) > 0.5
