"""The skill gate never silently turns off or gates on the wrong skills (issue #14, items 5 and 7)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from _retrieve_helpers import PRIOR_TASKS, fast_cfg

from hsr_curate.errors import HsrError
from hsr_curate.retrieve.pipeline import retrieve


@pytest.fixture(scope="module")
def skills(synth, tmp_path_factory) -> Path:
    from hsr_curate.config import ClusterConfig
    from hsr_curate.skills.stage import run_cluster

    out = tmp_path_factory.mktemp("gate") / "skills"
    run_cluster(synth["prior"], out, ClusterConfig(k=2))
    return out


def _plan(path: Path, skills_dir, subtasks) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"skills_dir": skills_dir, "chosen": {"subtasks": subtasks}}))
    return path


def _skill_of(skills: Path, text: str) -> int:
    from hsr_curate.skills.skillset import SkillSet

    return int(SkillSet.load(skills).assign([text])[0][0])


def _run(synth, plan, out, **kw):
    cfg = fast_cfg(no_copy=True, top_episodes=6, rerank=False)
    return retrieve(synth["prior"], synth["target"], out, cfg=cfg, plan=plan, **kw).tasks[0]


@pytest.mark.parametrize("bad", [99, -1, "1", 1.0, True], ids=["range", "negative", "str", "float", "bool"])
def test_a_bad_skill_index_is_an_error_naming_the_field(synth, skills, tmp_path, bad):
    plan = _plan(
        tmp_path / "PLAN.json", str(skills), [{"instruction": "open the drawer", "skill_index": bad}]
    )
    with pytest.raises(HsrError, match=r"chosen\.subtasks\[0\]\.skill_index"):
        _run(synth, plan, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_skills_from_another_prior_are_refused_by_content(synth, tmp_path):
    """Same episode indices and lengths, other instructions: only the fingerprint can tell."""
    from hsr_curate.config import ClusterConfig
    from hsr_curate.data import make_synthetic_dataset
    from hsr_curate.skills.stage import run_cluster

    other = make_synthetic_dataset(
        tmp_path / "other", n_episodes=12, length=30, tasks=PRIOR_TASKS[::-1], image_shape=None
    )
    theirs = tmp_path / "their_skills"
    run_cluster(other, theirs, ClusterConfig(k=2))
    plan = _plan(tmp_path / "PLAN.json", str(theirs), [{"instruction": "open the drawer", "skill_index": 0}])
    with pytest.raises(HsrError, match=r"skills\.json: field 'source\.fingerprint'"):
        _run(synth, plan, tmp_path / "out")


def test_a_copied_prior_keeps_its_skills(synth, skills, tmp_path):
    """The check is by content, not path: a copy of the prior (elsewhere) still matches."""
    import shutil

    copy = tmp_path / "moved_prior"
    shutil.copytree(synth["prior"], copy)
    s = _skill_of(skills, "open the drawer")
    plan = _plan(tmp_path / "PLAN.json", str(skills), [{"instruction": "open the drawer", "skill_index": s}])
    cfg = fast_cfg(no_copy=True, top_episodes=6, rerank=False)
    res = retrieve(copy, synth["target"], tmp_path / "out", cfg=cfg, plan=plan).tasks[0]
    assert res["method_stats"]["per_query"][0]["skill_gated"] is True


def test_relative_skills_dir_is_taken_from_the_plan_directory(synth, skills, tmp_path, monkeypatch):
    import shutil

    where = tmp_path / "plans"
    shutil.copytree(skills, where / "skills")
    s = _skill_of(skills, "open the drawer")
    plan = _plan(where / "PLAN.json", "skills", [{"instruction": "open the drawer", "skill_index": s}])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # `skills` does not exist relative to the working directory
    res = _run(synth, plan, tmp_path / "out")
    assert res["method_stats"]["per_query"][0]["skill_gated"] is True
    assert res["parameters"]["skill_gate"] is True
    assert res["plan"]["skills_dir"] == str((where / "skills").resolve())
    gone = _plan(
        tmp_path / "p2" / "PLAN.json", "nowhere", [{"instruction": "open the drawer", "skill_index": s}]
    )
    with pytest.raises(HsrError, match="field 'skills_dir'"):
        _run(synth, gone, tmp_path / "out2")


def test_retrieval_json_records_the_gate_as_it_ran(synth, skills, tmp_path):
    """Gate requested, but no subtask names a skill: retrieval.json says it did not run."""
    plan = _plan(tmp_path / "PLAN.json", str(skills), [{"instruction": "open the drawer"}])
    res = _run(synth, plan, tmp_path / "out")
    assert res["method_stats"]["per_query"][0]["skill_gated"] is False
    on_disk = json.loads((tmp_path / "out" / "retrieval.json").read_text())
    assert on_disk["parameters"]["skill_gate"] is False and res["parameters"]["skill_gate"] is False
    s = _skill_of(skills, "open the drawer")
    plan = _plan(
        tmp_path / "p2" / "PLAN.json", str(skills), [{"instruction": "open the drawer", "skill_index": s}]
    )
    assert _run(synth, plan, tmp_path / "out2")["parameters"]["skill_gate"] is True


def test_plan_stores_skills_dir_absolute(skills, tmp_path, monkeypatch):
    from _helpers import invoke

    monkeypatch.chdir(skills.parent)
    res = invoke(
        "plan",
        "open the drawer and pick up the red block",
        "--skills",
        "skills",
        "--out",
        str(tmp_path / "P.json"),
    )
    assert res.exit_code == 0, res.stderr
    doc = json.loads((tmp_path / "P.json").read_text())
    assert doc["skills_dir"] == str(skills.resolve())


def test_overwrite_never_deletes_an_input(synth, tmp_path):
    """--out equal to (or a parent of) an input dataset is refused, --overwrite or not."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(synth["prior"], data / "prior")
    shutil.copytree(synth["target"], data / "target")
    cfg = fast_cfg(method="all")
    for out in (data / "prior", data):
        with pytest.raises(HsrError, match="input"):
            retrieve(data / "prior", data / "target", out, cfg=cfg, overwrite=True)
    assert (data / "prior" / "meta" / "info.json").is_file() and (
        data / "target" / "meta" / "info.json"
    ).is_file()


def _edited_skills(skills: Path, dest: Path, edit) -> Path:
    import shutil

    import pandas as pd

    shutil.copytree(skills, dest)
    f = dest / "episode_skills.parquet"
    out = edit(pd.read_parquet(f))
    if isinstance(out, bytes):
        f.write_bytes(out)
    else:
        out.to_parquet(f, index=False)
    return dest


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # an episode dropped from the table, or renumbered: before, the gate silently left it out
        (lambda df: df.iloc[1:], "field 'episode_index' misses 1 of the prior's episodes"),
        (lambda df: df.assign(episode_index=df["episode_index"].replace({0: 999})), "misses 1 of the prior"),
        (lambda df: df.assign(skill_index=df["skill_index"] + 0.5), "field 'skill_index' must hold integers"),
        (
            lambda df: df.assign(episode_index=df["episode_index"].replace({1: 0})),
            "episode 0 has more than one",
        ),
        (lambda df: b"not parquet", "cannot read this parquet file"),
    ],
)
def test_an_edited_or_damaged_episode_skills_table_is_refused(synth, skills, tmp_path, edit, message):
    from hsr_curate.data import open_dataset
    from hsr_curate.retrieve.inputs import load_episode_skills

    bad = _edited_skills(skills, tmp_path / "skills", edit)
    with pytest.raises(HsrError, match=message) as e:
        load_episode_skills(bad, open_dataset(synth["prior"]))
    assert str(e.value).startswith(str(bad / "episode_skills.parquet")) and "\n" not in str(e.value)
    df, have = load_episode_skills(skills, open_dataset(synth["prior"]))  # the table as cluster wrote it
    assert len(df) == open_dataset(synth["prior"]).num_episodes and have


def test_centroids_that_are_not_an_npy_array_are_refused_naming_the_file(skills, tmp_path):
    import shutil

    from hsr_curate.skills.skillset import SkillSet

    bad = tmp_path / "skills"
    shutil.copytree(skills, bad)
    (bad / "centroids.npy").write_bytes(b"garbage, not .npy")
    with pytest.raises(HsrError, match=re.escape(f"{bad / 'centroids.npy'}: not a NumPy .npy array")):
        SkillSet.load(bad)
