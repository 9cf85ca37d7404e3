"""Plan fixtures: a real skills dir built from the benchmark's prior instructions (no dataset)."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def skills_dir(tmp_path_factory) -> Path:
    from hsr_curate.config import ClusterConfig
    from hsr_curate.sim.tasks import get_suite
    from hsr_curate.skills.stage import build_skillset
    from hsr_curate.text import TextEmbedder

    tasks = [t.instruction for t in get_suite("prior")]
    eps = pd.DataFrame({"episode_index": range(len(tasks)), "task": tasks, "length": [20] * len(tasks)})
    emb = TextEmbedder(cache_dir=tmp_path_factory.mktemp("emb"))
    ss, _, _ = build_skillset(eps, ClusterConfig(k=10), emb)
    return ss.save(tmp_path_factory.mktemp("skills") / "skills")
