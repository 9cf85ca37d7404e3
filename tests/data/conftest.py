"""Real LeRobot datasets, written by lerobot itself once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("SVT_LOG", "1")

from hsr_curate.data import make_synthetic_dataset, open_dataset  # noqa: E402

IMG_LENGTHS = [12, 20, 9, 15, 11]
VID_LENGTHS = [10, 16, 8, 12]


@pytest.fixture(scope="session")
def datasets_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("lerobot")


@pytest.fixture(scope="session")
def img_root(datasets_dir) -> Path:
    """Image features (PNG in parquet), two cameras, two tasks alternating by episode."""
    return make_synthetic_dataset(
        datasets_dir / "img", n_episodes=5, length=IMG_LENGTHS, cameras=("image", "wrist_image"), seed=1
    )


@pytest.fixture(scope="session")
def img_b_root(datasets_dir) -> Path:
    """Same layout as ``img_root``, other tasks: the 'target' side of a merge."""
    return make_synthetic_dataset(
        datasets_dir / "img_b",
        n_episodes=3,
        length=[7, 9, 6],
        cameras=("image", "wrist_image"),
        tasks=("turn on the stove", "open the drawer"),
        seed=2,
        repo_id="local/target",
    )


@pytest.fixture(scope="session")
def vid_root(datasets_dir) -> Path:
    """Video features (AV1 mp4, all episodes in one file)."""
    return make_synthetic_dataset(
        datasets_dir / "vid", n_episodes=4, length=VID_LENGTHS, image_shape=(64, 64, 3), video=True, seed=3
    )


@pytest.fixture(scope="session")
def fps10_root(datasets_dir) -> Path:
    return make_synthetic_dataset(
        datasets_dir / "fps10", n_episodes=2, length=5, fps=10, cameras=("image", "wrist_image")
    )


@pytest.fixture(scope="session")
def act6_root(datasets_dir) -> Path:
    return make_synthetic_dataset(
        datasets_dir / "act6", n_episodes=2, length=5, action_dim=6, cameras=("image", "wrist_image")
    )


@pytest.fixture()
def img(img_root):
    return open_dataset(img_root)


@pytest.fixture()
def vid(vid_root):
    return open_dataset(vid_root)


def _leftovers(parent: Path, name: str) -> list[Path]:
    return [p for p in parent.iterdir() if p.name == name or p.name.startswith(f".{name}.")]


@pytest.fixture()
def leftovers():
    """``leftovers(parent, name)``: what an aborted write to ``parent/name`` left (output or temp dirs)."""
    return _leftovers
