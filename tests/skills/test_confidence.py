"""Skill confidence: the split, the arithmetic checked by hand, and ``score`` end to end."""

from __future__ import annotations

import json
import math
import os
from dataclasses import fields

import numpy as np
import pandas as pd
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.skills.confidence import (
    ScoreResult,
    aggregate,
    confidence_scores,
    primary_skills,
    split_by_skill,
)

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def test_split_is_stratified_deterministic_and_keeps_singletons_in_train():
    skill_of = {e: e % 4 for e in range(11)} | {11: 4}  # skills 0-2: 3 eps, skill 3: 2 eps, skill 4: 1 ep
    s = split_by_skill(skill_of, 0.2, seed=0, k=6)
    assert sorted(s.train + s.val) == list(range(12)) and not set(s.train) & set(s.val)
    per_skill = {k: [e for e in s.val if skill_of[e] == k] for k in range(5)}
    assert all(len(per_skill[k]) == 1 for k in range(4)) and per_skill[4] == []  # >= 1 each, never all
    assert 11 in s.train and s.unvalidated == [4, 5]  # skill 5 has no episodes at all
    assert split_by_skill(skill_of, 0.2, seed=0, k=6) == s
    big = split_by_skill({e: 0 for e in range(10)}, 0.3, seed=1)
    assert len(big.val) == 3
    assert split_by_skill({e: 0 for e in range(2)}, 0.9, seed=0).val.__len__() == 1  # at most n - 1


def test_primary_skill_is_the_most_similar_row():
    df = pd.DataFrame({"episode_index": [0, 0, 1], "skill_index": [2, 1, 0], "similarity": [0.3, 0.9, 0.5]})
    assert primary_skills(df) == {0: 1, 1: 0}


def test_confidence_by_hand():
    conf = confidence_scores(
        {0: 1.0, 1: 3.0, 2: 2.0}, {0: 10, 1: 20, 2: 30}, {0: 1, 1: 2, 2: 1}, alpha=0.6, beta=0.8
    )
    assert [conf[s]["L_norm"] for s in range(3)] == [0.0, 1.0, 0.5]
    assert [conf[s]["H_norm"] for s in range(3)] == [0.0, 0.5, 1.0]
    assert conf[0]["C"] == 1.0
    assert conf[1]["C"] == pytest.approx(math.exp(-0.6 - 0.4))
    assert conf[2]["C"] == pytest.approx(math.exp(-0.3 - 0.8))
    assert conf[1]["n_val"] == 2 and not conf[1]["imputed"]


def test_all_equal_normalises_to_zero_and_missing_loss_is_imputed_as_max():
    conf = confidence_scores({0: 2.0, 1: 2.0}, {0: 5, 1: 5}, {0: 1, 1: 1}, 0.6, 0.8)
    assert all(c["L_norm"] == 0 and c["H_norm"] == 0 and c["C"] == 1.0 for c in conf.values())
    conf = confidence_scores({0: 1.0, 1: 4.0, 2: None}, {0: 5, 1: 5, 2: 5}, {0: 1, 1: 1}, 0.6, 0.8)
    assert conf[2]["L_val"] == 4.0 and conf[2]["imputed"] and conf[2]["n_val"] == 0
    assert conf[2]["C"] == pytest.approx(math.exp(-0.6))


def test_aggregate_by_hand():
    s = split_by_skill({0: 0, 1: 0, 2: 1, 3: 1, 4: 2}, 0.5, seed=0, k=3)
    traj = {e: float(e) for e in s.val}
    l_val, hor, n_val = aggregate(s, traj, {e: 10 + e for e in range(5)}, 3)
    for k in (0, 1):
        (v,) = [e for e in s.val if e in ({0, 1} if k == 0 else {2, 3})]
        assert l_val[k] == v and hor[k] == 10 + v and n_val[k] == 1
    assert l_val[2] is None and hor[2] == 14 and n_val[2] == 0  # the single episode's length


TASKS = ("pick up the red block", "open the drawer", "turn on the stove", "push the button")


@pytest.fixture(scope="module")
def scored_prior(tmp_path_factory):
    """7 episodes, skill = episode % 4: skills 0-2 have 2 episodes each, skill 3 only one."""
    from hsr_curate.data import make_synthetic_dataset

    base = tmp_path_factory.mktemp("score")
    lengths = [8, 9, 10, 11, 12, 13, 14]
    return make_synthetic_dataset(base / "prior", n_episodes=7, length=lengths, tasks=TASKS, image_shape=None)


def _skills_dir(path):
    path.mkdir()
    skills = [
        {"skill_index": i, "name": t.split()[0], "instructions": [t], "examples": [t], "confidence": None}
        for i, t in enumerate(TASKS)
    ]
    (path / "skills.json").write_text(json.dumps({"schema_version": 1, "skills": skills}))
    np.save(path / "centroids.npy", np.eye(4, 384, dtype=np.float32))
    eps = pd.DataFrame(
        {"episode_index": range(7), "skill_index": [e % 4 for e in range(7)], "similarity": 1.0}
    )
    eps.to_parquet(path / "episode_skills.parquet", index=False)
    return path


def test_score_end_to_end(scored_prior, tmp_path, monkeypatch):
    from hsr_curate.config import ScoreConfig
    from hsr_curate.skills.confidence import run_score
    from hsr_curate.skills.skillset import SkillSet

    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    skills = _skills_dir(tmp_path / "skills")
    cfg = ScoreConfig(steps=6, batch_size=8, use_images=False)
    before = {f.name: f.read_bytes() for f in skills.iterdir()}
    rep = run_score(scored_prior, skills, cfg, show_progress=False)
    assert rep.n_val == 3 and rep.unvalidated_skills == [3] and not rep.reused_finetune
    out = tmp_path / "skills-scored"  # the default: a new dir beside the input, which is left as it was
    assert rep.out == out and {f.name: f.read_bytes() for f in skills.iterdir()} == before
    assert {f.name for f in out.iterdir()} == {*before, "score.json"}
    ss = SkillSet.load(out)
    assert ss.scored and not SkillSet.load(skills).scored
    by = {s["skill_index"]: s for s in rep.skills}
    assert by[3]["imputed"] and by[3]["n_val"] == 0 and by[3]["H"] == 11  # episode 3 is 11 frames long
    assert by[3]["L_val"] == max(by[k]["L_val"] for k in range(3))
    lengths = [8, 9, 10, 11, 12, 13, 14]
    for k in range(3):
        (v,) = [e for e in rep.val_episodes if e % 4 == k]
        assert by[k]["n_val"] == 1 and by[k]["H"] == lengths[v]
        assert by[k]["L_val"] == pytest.approx(rep.val_traj_loss[str(v)])
    expect = confidence_scores(
        {k: by[k]["L_val"] for k in range(4)}, {k: by[k]["H"] for k in range(4)}, {}, 0.6, 0.8
    )
    for k in range(4):
        assert ss.confidence(k) == pytest.approx(expect[k]["C"]) and 0 < ss.confidence(k) <= 1
    doc = json.loads((out / "score.json").read_text())
    assert doc["cache_key"] == rep.cache_key and doc["skills_key"] == rep.skills_key
    with pytest.raises(HsrError, match="exists"):  # an existing output is not replaced silently
        run_score(scored_prior, skills, cfg, show_progress=False)
    # same data + training config: the finetune is reused and the losses are identical; alpha only reweights
    again = run_score(
        scored_prior, skills, cfg.model_copy(update={"alpha": 2.0}), out=tmp_path / "a2", show_progress=False
    )
    assert again.reused_finetune and again.cache_key == rep.cache_key
    assert again.skills_key == rep.skills_key  # the same clustering was scored
    assert [s["L_val"] for s in again.skills] == [s["L_val"] for s in rep.skills]


OTHER_RUN = """
import sys, time
from pathlib import Path
from hsr_curate.fsutil import output_lock
work, aside, done, marker = map(Path, sys.argv[1:])
with output_lock(work):  # what a run training this entry holds
    marker.write_text("training")
    time.sleep(1.5)
    aside.rename(done)  # its policy lands in the cache
"""


def test_a_run_waits_for_another_that_trains_the_same_entry_and_reads_its_policy(
    scored_prior, tmp_path, monkeypatch, capsys
):
    """Two runs of one key (two terminals): the second neither trains nor touches the first's
    checkpoints; it waits, says so, and reads the policy the first one caches."""
    import subprocess
    import sys
    import time

    from hsr_curate.config import ScoreConfig
    from hsr_curate.skills.confidence import run_score

    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    skills = _skills_dir(tmp_path / "skills")
    cfg = ScoreConfig(steps=6, batch_size=8, use_images=False)
    first = run_score(scored_prior, skills, cfg, out=tmp_path / "s1", show_progress=False)
    done = tmp_path / "cache" / "score" / first.cache_key
    aside, marker = tmp_path / "entry", tmp_path / "marker"
    done.rename(aside)  # as if the first run were still training it
    work = done.with_name(done.name + ".partial")
    child = subprocess.Popen([sys.executable, "-c", OTHER_RUN, str(work), str(aside), str(done), str(marker)])
    try:
        for _ in range(300):
            if marker.exists():
                break
            time.sleep(0.05)
        capsys.readouterr()
        second = run_score(scored_prior, skills, cfg, out=tmp_path / "s2", show_progress=False)
    finally:
        child.wait(timeout=60)
    assert child.returncode == 0
    assert "waiting for the run that trains" in capsys.readouterr().err
    assert second.reused_finetune
    assert [s["L_val"] for s in second.skills] == [s["L_val"] for s in first.skills]
    assert not work.exists() and not (work.parent / f".{work.name}.lock").exists()


def test_score_verb_json(scored_prior, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from hsr_curate.cli import app

    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    skills = _skills_dir(tmp_path / "skills")
    (tmp_path / "run.yaml").write_text("score:\n  batch_size: 8\n  use_images: false\n")
    args = [
        "score",
        str(scored_prior),
        "--skills",
        str(skills),
        "--steps",
        "3",
        "--beta",
        "0.5",
        "--seed",
        "2",
    ]
    res = CliRunner().invoke(app, [*args, "--config", str(tmp_path / "run.yaml"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["config"]["beta"] == 0.5 and len(doc["skills"]) == 4
    assert doc["out"] == str(tmp_path / "skills-scored") and (tmp_path / "skills-scored/score.json").is_file()
    assert list(doc) == [f.name for f in fields(ScoreResult)]  # --json is the stage's result ...
    assert json.loads((tmp_path / "skills-scored/score.json").read_text()) == doc  # ... and score.json
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "mine"), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["out"] == str(tmp_path / "mine")
    assert not (tmp_path / "skills" / "score.json").exists()


def test_the_scoring_policy_is_the_train_stage_policy_for_its_inputs(tmp_path, monkeypatch):
    """score trains "the train stage's policy for these inputs": every policy and fit setting comes
    from ``TrainConfig`` (its cache key hashes it), so a changed TrainConfig default (image size,
    encoder, augmentation) changes what score trains, not only its key."""
    from typing import Literal

    import hsr_curate.skills.confidence as conf
    import hsr_curate.train.trainer as trainer
    from hsr_curate.config import ScoreConfig, TrainConfig
    from hsr_curate.data import make_synthetic_dataset

    class Other(TrainConfig):  # other defaults than the shipped ones
        image_size: int = 24
        encoder: Literal["film", "spatial_softmax"] = "spatial_softmax"
        shift_pad: int = 2
        state_noise: float = 0.05

    monkeypatch.setattr(conf, "TrainConfig", Other)
    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    seen = {}
    real_fit = trainer.fit

    def fit(pool, phases, bcfg, norm, opts, *a, **kw):
        seen.update(bcfg=bcfg, opts=opts, frames=pool)
        return real_fit(pool, phases, bcfg, norm, opts, *a, **kw)

    monkeypatch.setattr(trainer, "fit", fit)
    prior = make_synthetic_dataset(tmp_path / "prior", n_episodes=7, length=8, tasks=TASKS)
    conf.run_score(
        prior, _skills_dir(tmp_path / "skills"), ScoreConfig(steps=2, batch_size=4), show_progress=False
    )
    b, o = seen["bcfg"], seen["opts"]
    assert (b.image_size, b.encoder) == (24, "spatial_softmax")
    assert (o.shift_pad, o.state_noise) == (2, 0.05)
