"""The ground-truth references: ``oracle`` (every subtask's prior segments) and ``oracle-first``."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from hsr_curate.bench.keys import oracle_key
from hsr_curate.bench.oracle import oracle_segments, write_oracle
from hsr_curate.bench.report import ORACLE_NOTE, to_markdown
from hsr_curate.bench.variants import variant
from hsr_curate.sim.generate import read_sim_meta
from hsr_curate.sim.tasks import get_task

TARGET = "bowl_in_top_drawer_and_close"


def _segment_subtasks(prior: Path, rows: pd.DataFrame) -> set[tuple]:
    """(skill, obj, target) of the prior subtask each manifest row covers, read back from the meta."""
    from hsr_curate.sim.tasks import TaskSpec

    meta = read_sim_meta(prior)
    specs = {t["name"]: TaskSpec.from_dict(t) for t in meta["tasks"]}
    episodes = {int(e["episode_index"]): e for e in meta["episodes"]}
    out = set()
    for r in rows.itertuples():
        ep = episodes[r.episode_index]
        spec = specs[ep["task"]]
        j = [tuple(b) for b in ep["subtask_boundaries"]].index((r.from_frame, r.to_frame))
        s = spec.subtasks[j]
        out.add((s.skill, s.obj, s.target))
    return out


def test_oracle_first_keeps_only_the_first_subtasks_segments(sim_prior: Path) -> None:
    spec = get_task("targets", TARGET)
    every, used_every = oracle_segments(sim_prior, spec)
    first, used_first = oracle_segments(sim_prior, spec, first_subtask_only=True)
    assert len(used_every) == 2 and len(used_first) == 1
    assert used_first[0] == used_every[0]
    assert set(first["subtask"]) == {0} and set(every["subtask"]) == {0, 1}
    # the first subtask's rows are the same either way; the second subtask's are dropped
    assert first.equals(every[every["subtask"] == 0].reset_index(drop=True))
    assert _segment_subtasks(sim_prior, first) == {("pick_place", "black_bowl", "top_drawer")}
    assert ("close_drawer", None, "top_drawer") in _segment_subtasks(sim_prior, every)


def test_oracle_first_is_its_own_step_and_labelled_as_ground_truth(sim_prior: Path, tmp_path: Path) -> None:
    spec = get_task("targets", TARGET)
    v = variant("oracle-first")
    assert v.oracle_input and v.first_subtask_only and v.train_mode == "cotrain"
    assert not variant("oracle").first_subtask_only
    # its own cache key; the plain oracle keeps the key existing bench dirs hold
    assert oracle_key("p", spec, True) != oracle_key("p", spec)
    write_oracle(sim_prior, spec, tmp_path / "r", first_subtask_only=True)
    summary = json.loads((tmp_path / "r" / "retrieval.json").read_text())
    assert summary["subtasks"] == "first" and "oracle input" in summary["ground_truth"]
    manifest = pd.read_parquet(tmp_path / "r" / "manifest.parquet")
    assert set(manifest["subtask"]) == {spec.subtasks[0].instruction}
    # the report names it and marks it with the ground-truth dagger
    df = pd.DataFrame(
        [
            {"method": m, "task": TARGET, "seed": 0, "success_rate": s, "oracle_input": o}
            for m, s, o in [("bc", 0.1, False), ("oracle-first", 0.4, True)]
        ]
    )
    table = to_markdown(df)
    assert "Oracle, first subtask only †" in table and ORACLE_NOTE in table
