"""Fixtures for the skills tests: a small LeRobot prior written by lerobot, with sim instructions."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def libero90() -> list[dict]:
    return json.loads((DATA / "libero90.json").read_text())["tasks"]


@pytest.fixture(scope="session")
def prior_instructions() -> list[str]:
    from hsr_curate.sim.tasks import get_suite

    return [t.instruction for t in get_suite("prior")]


@pytest.fixture(scope="session")
def embedder(tmp_path_factory):
    from hsr_curate.text import TextEmbedder

    return TextEmbedder(cache_dir=tmp_path_factory.mktemp("emb"))


@pytest.fixture(scope="session")
def small_prior(tmp_path_factory, prior_instructions) -> Path:
    """One short episode per prior-suite task, no images (dataset writing dominates test time)."""
    from hsr_curate.data import make_synthetic_dataset

    n = len(prior_instructions)
    root = tmp_path_factory.mktemp("prior") / "prior"
    return make_synthetic_dataset(
        root, n_episodes=n, length=[3 + i % 4 for i in range(n)], tasks=prior_instructions, image_shape=None
    )
