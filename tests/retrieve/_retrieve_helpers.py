"""Helpers shared by the retrieval tests (a plain module: conftest files are not importable)."""

from __future__ import annotations

PRIOR_TASKS = ("pick up the red block", "open the drawer", "turn on the stove", "push the mug to the left")
TARGET_TASK = "open the drawer and pick up the red block"


def fast_cfg(**kw):
    from hsr_curate.config import RetrieveConfig

    base = {"vae_epochs": 2, "vae_hidden": 32, "top_episodes": 0.25}
    base.update(kw)
    return RetrieveConfig(**base)
