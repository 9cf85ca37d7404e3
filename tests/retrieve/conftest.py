"""Small synthetic prior/target pairs shared by the retrieval tests (written once per session)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from _retrieve_helpers import PRIOR_TASKS, TARGET_TASK


@pytest.fixture(scope="session", autouse=True)
def _retrieve_cache(tmp_path_factory):
    """Encoders trained by these tests go to a private cache."""
    old = os.environ.get("HSR_CURATE_CACHE")
    os.environ["HSR_CURATE_CACHE"] = str(tmp_path_factory.mktemp("hsr_cache"))
    yield
    if old is None:
        os.environ.pop("HSR_CURATE_CACHE", None)
    else:
        os.environ["HSR_CURATE_CACHE"] = old


@pytest.fixture(scope="session")
def synth(tmp_path_factory) -> dict[str, Path]:
    from hsr_curate.data import make_synthetic_dataset

    root = tmp_path_factory.mktemp("retrieve_synth")
    prior = make_synthetic_dataset(
        root / "prior", n_episodes=12, length=30, tasks=PRIOR_TASKS, image_shape=None
    )
    target = make_synthetic_dataset(
        root / "target", n_episodes=2, length=25, tasks=(TARGET_TASK,), image_shape=None, seed=1
    )
    multi = make_synthetic_dataset(
        root / "multi",
        n_episodes=2,
        length=20,
        tasks=(TARGET_TASK, "turn on the stove and push the mug"),
        image_shape=None,
        seed=2,
    )
    plan = root / "PLAN.json"
    plan.write_text(
        json.dumps(
            {
                "chosen": {
                    "subtasks": [
                        {"instruction": "open the drawer", "skill_index": 1},
                        {"instruction": "pick up the red block", "skill_index": 0},
                    ]
                }
            }
        )
    )
    return {"prior": prior, "target": target, "multi": multi, "plan": plan, "root": root}
