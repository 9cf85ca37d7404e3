"""Frame loading: images decoded once and matched to their frames, chunks built by index arithmetic."""

from __future__ import annotations

import numpy as np
import pytest

from hsr_curate.data import open_dataset
from hsr_curate.data.synthetic import frame_image
from hsr_curate.train.data import concat_frames, load_frames


@pytest.fixture(scope="module")
def frames(target_root):
    return load_frames(open_dataset(target_root), image_size=16)


def test_load_frames_shapes_and_pixels(frames, target_root):
    src = open_dataset(target_root)
    assert frames.images.shape == (36, 2, 3, 16, 16) and frames.images.dtype == np.uint8
    assert frames.cameras == ["images.image", "images.wrist_image"]
    low = src.read_lowdim(["state", "action"])
    np.testing.assert_array_equal(frames.state, low["state"])
    np.testing.assert_array_equal(frames.action, low["action"])
    for i in (0, 13, 14, 35):  # first/last frames of episodes: the pixels name (episode, frame)
        ep, fr = int(low["episode_index"][i]), int(low["frame_index"][i])
        expect = frame_image(ep, fr, (16, 16, 3)).transpose(2, 0, 1)
        np.testing.assert_array_equal(frames.images[i, 0], expect)
    assert [frames.tasks[t] for t in frames.task_index[[0, 14]]] == [
        "pick up the red block",
        "open the drawer",
    ]
    assert frames.ep_end[0] == 14 and frames.ep_end[14] == 24 and frames.ep_end[-1] == 36


def test_select_and_concat(frames):
    sub = frames.select_episodes([1])
    assert len(sub) == 10 and set(sub.ep_end) == {10}
    both = concat_frames([sub, frames.select_episodes([0])])
    assert len(both) == 24 and both.num_episodes == 2
    assert sorted(both.tasks) == ["open the drawer", "pick up the red block"]
    assert [both.tasks[t] for t in both.task_index[[0, 10]]] == ["open the drawer", "pick up the red block"]


def test_pool_chunks_pad_at_episode_end(frames):
    import torch

    from hsr_curate.train.policy import Normalizer
    from hsr_curate.train.trainer import Pool

    norm = Normalizer.fit(frames.state, frames.action)
    pool = Pool(frames, norm, np.zeros((len(frames.tasks), 4), np.float32), chunk=4)
    _, _, text, target, valid = pool.batch(torch.tensor([0, 12]))
    a = (frames.action - norm.action_mean) / norm.action_std
    np.testing.assert_allclose(target[0].numpy(), a[0:4], rtol=1e-6)
    assert valid[1].tolist() == [1, 1, 0, 0]  # frame 12 of a 14-frame episode: two real steps
    np.testing.assert_allclose(target[1].numpy(), a[[12, 13, 13, 13]], rtol=1e-6)
    assert text.shape == (2, 4)


def test_random_shift_keeps_shape_and_content():
    import torch

    from hsr_curate.train.trainer import random_shift

    x = torch.arange(2 * 1 * 3 * 8 * 8, dtype=torch.float32).view(2, 1, 3, 8, 8)
    y = random_shift(x, torch.Generator().manual_seed(0), pad=2)
    assert y.shape == x.shape
    assert set(y.unique().tolist()) <= set(x.unique().tolist())


def test_video_frames_decode_to_their_own_frame(tmp_path):
    from hsr_curate.data import make_synthetic_dataset

    root = make_synthetic_dataset(
        tmp_path / "vid", n_episodes=2, length=[6, 5], image_shape=(64, 64, 3), video=True
    )
    src = open_dataset(root)
    f = load_frames(src, episodes=[1], image_size=64)
    assert f.images.shape == (5, 1, 3, 64, 64)
    for i, fr in enumerate(range(5)):  # lossy codec: nearest to its own frame, not a neighbour's
        errs = [np.abs(f.images[i, 0].astype(int) - frame_image(1, g, (64, 64, 3)).transpose(2, 0, 1)).mean()
                for g in range(5)]  # fmt: skip
        assert int(np.argmin(errs)) == fr
