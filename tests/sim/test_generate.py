"""Generated datasets: reload in lerobot with the documented features; metadata is consistent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.sim.generate import generate, read_sim_meta
from hsr_curate.sim.tasks import get_suite


def _check_dataset(root: Path, suite: str, episodes_per_task: int) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((root / "meta" / "info.json").read_text())
    ds = LeRobotDataset(info.get("repo_id", f"hsr_sim/{suite}"), root=root)
    assert ds.fps == 20
    f = ds.meta.features
    assert tuple(f["observation.state"]["shape"]) == (8,) and tuple(f["action"]["shape"]) == (7,)
    assert f["observation.images.image"]["dtype"] == "image"
    assert f["observation.images.wrist_image"]["dtype"] == "image"
    assert tuple(f["subtask_index"]["shape"]) == (1,)
    meta = read_sim_meta(root)
    n_tasks = len(get_suite(suite))
    assert meta["suite"] == suite and len(meta["tasks"]) == n_tasks
    assert ds.meta.total_episodes == n_tasks * episodes_per_task == len(meta["episodes"])
    assert ds.meta.total_frames == sum(e["length"] for e in meta["episodes"])
    assert set(ds.meta.tasks.index) == {t.instruction for t in get_suite(suite)}
    # one episode, end to end: frame task string, subtask boundaries, action range, image decode
    ep = meta["episodes"][-1]
    start = int(ds.meta.episodes[ep["episode_index"]]["dataset_from_index"])
    first, last = ds[start], ds[start + ep["length"] - 1]
    assert first["task"] == ep["instruction"]
    assert first["observation.images.image"].shape[0] == 3  # lerobot returns CHW float images
    bounds = ep["subtask_boundaries"]
    assert bounds[0][0] == 0 and bounds[-1][1] == ep["length"]
    assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
    assert int(last["subtask_index"]) == len(bounds) - 1
    actions = np.stack([ds[start + i]["action"].numpy() for i in range(0, ep["length"], 5)])
    assert np.abs(actions).max() <= 1.0 + 1e-6


def test_sim_targets_fixture_reloads(sim_targets: Path):
    _check_dataset(sim_targets, "targets", 5)


def test_sim_prior_fixture_reloads(sim_prior: Path):
    _check_dataset(sim_prior, "prior", 2)


def test_generate_subset_refuses_overwrite_and_is_reproducible(tmp_path: Path):
    names = [get_suite("prior")[4].name]
    a = generate("prior", tmp_path / "a", 1, seed=5, image_size=32, tasks=names, progress=False)
    assert a.n_episodes == 1 and a.n_frames > 10
    with pytest.raises(HsrError, match="exists"):
        generate("prior", tmp_path / "a", 1, seed=5, image_size=32, tasks=names, progress=False)
    generate("prior", tmp_path / "b", 1, seed=5, image_size=32, tasks=names, progress=False)
    ea, eb = (read_sim_meta(tmp_path / x)["episodes"] for x in "ab")
    assert ea == eb
    assert not list(tmp_path.glob(".*tmp*"))  # atomic: no temp dirs left behind
    with pytest.raises(HsrError, match="no task"):
        generate("prior", tmp_path / "c", 1, tasks=["nope"], progress=False)


def test_failed_expert_episodes_are_retried_with_a_new_seed(tmp_path: Path, monkeypatch):
    import hsr_curate.sim.generate as gen

    real, seen = gen.rollout, []

    def flaky(env, task, seed, max_steps=None):
        seen.append(seed)
        return None if len(seen) == 1 else real(env, task, seed, max_steps)

    monkeypatch.setattr(gen, "rollout", flaky)
    names = [get_suite("prior")[0].name]
    r = gen.generate("prior", tmp_path / "d", 1, image_size=32, tasks=names, progress=False)
    assert r.retries == 1 and len(set(seen)) == 2
    ep = read_sim_meta(tmp_path / "d")["episodes"][0]
    assert ep["attempts"] == 2 and ep["seed"] == seen[1]
