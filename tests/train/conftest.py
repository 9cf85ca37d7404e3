"""Tiny LeRobot datasets (written by lerobot) for the trainer tests: a target and a retrieval output."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("SVT_LOG", "1")

CAMS = ("image", "wrist_image")


@pytest.fixture(scope="session")
def target_root(tmp_path_factory) -> Path:
    from hsr_curate.data import make_synthetic_dataset

    root = tmp_path_factory.mktemp("train") / "target"
    return make_synthetic_dataset(root, n_episodes=3, length=[14, 10, 12], cameras=CAMS, seed=1)


@pytest.fixture(scope="session")
def retrieved_dir(tmp_path_factory) -> Path:
    """A retrieval output: ``d_lang/`` (4 episodes, other tasks) and ``d_rerank/`` (2 episodes)."""
    from hsr_curate.data import make_synthetic_dataset

    out = tmp_path_factory.mktemp("retrieval") / "out"
    make_synthetic_dataset(
        out / "d_lang",
        n_episodes=4,
        length=10,
        cameras=CAMS,
        seed=2,
        tasks=("open the drawer", "turn on the stove"),
    )
    make_synthetic_dataset(out / "d_rerank", n_episodes=2, length=8, cameras=CAMS, seed=3)
    return out


@pytest.fixture
def tiny_config():
    """A factory of TrainConfigs that train in a second: 16x16 images, batch 8, few steps."""
    from hsr_curate.config import TrainConfig

    def make(**kw):
        base = dict(pretrain_steps=4, finetune_steps=4, batch_size=8, chunk=4, image_size=16, save_every=3)
        return TrainConfig(**(base | kw))

    return make
