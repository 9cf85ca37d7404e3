import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hsr_curate.errors import DataError, HsrError
from hsr_curate.skills.skillset import SkillSet, update_confidence


@pytest.fixture(scope="module")
def skills_dir(tmp_path_factory, small_prior, embedder):
    from hsr_curate.config import ClusterConfig
    from hsr_curate.skills.stage import run_cluster

    out = tmp_path_factory.mktemp("sk") / "skills"
    cfg = ClusterConfig(k=10, embedder={"cache_dir": embedder.cache_dir})
    run_cluster(small_prior, out, cfg, plot=True)
    return out


def test_artifacts_follow_the_contract(skills_dir, small_prior):
    data = json.loads((skills_dir / "skills.json").read_text())
    assert data["schema_version"] == 1 and data["k"] == 10 and data["source"]["root"] == str(small_prior)
    keys = {
        "skill_index",
        "name",
        "n_instructions",
        "n_episodes",
        "n_frames",
        "mean_length",
        "examples",
        "instructions",
        "cohesion",
        "confidence",
    }
    assert all(keys <= set(s) for s in data["skills"])
    assert sum(s["n_episodes"] for s in data["skills"]) == data["n_episodes"]
    ep = pd.read_parquet(skills_dir / "episode_skills.parquet")
    assert list(ep.columns) == ["episode_index", "skill_index", "similarity"]
    assert ep["skill_index"].between(0, 9).all() and len(ep) == data["n_episodes"]
    assert (skills_dir / "skills_map.png").stat().st_size > 10_000


def test_assign_matches_cluster_labels_and_generalises(skills_dir):
    ss = SkillSet.load(skills_dir)
    assert not ss.scored and ss.confidence(0) == 1.0
    for s in ss.skills:
        idx, sim = ss.assign(s["instructions"])
        assert (idx == s["skill_index"]).all() and (sim > 0).all()
    on = ss.assign(["turn on the stove"])[0][0]
    off = ss.assign(["turn off the stove"])[0][0]
    assert ss.assign(["please switch the burner on"])[0][0] == on  # unseen wording
    assert on != off


def test_centroids_recomputed_when_missing(skills_dir, tmp_path):
    d = tmp_path / "copy"
    d.mkdir()
    (d / "skills.json").write_text((skills_dir / "skills.json").read_text())
    a, b = SkillSet.load(skills_dir), SkillSet.load(d)
    texts = ["put the mug in the basket", "open the top drawer"]
    assert np.array_equal(a.assign(texts)[0], b.assign(texts)[0])


def test_confidence_update_roundtrip(skills_dir, tmp_path):
    import shutil

    d = tmp_path / "scored"
    shutil.copytree(skills_dir, d)
    ss = SkillSet.load(d)
    conf = {
        i: {"L_val": 0.1, "H": 50.0, "L_norm": 0.5, "H_norm": 0.5, "C": 0.4 + 0.05 * i, "n_val": 3}
        for i in range(ss.k)
    }
    update_confidence(d, conf)
    again = SkillSet.load(d)
    assert again.scored and again.confidence(2) == pytest.approx(0.5)
    with pytest.raises(HsrError, match="missing"):
        ss.with_confidence({0: {"C": 1.0}})


def test_load_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        SkillSet.load(tmp_path)
    (tmp_path / "skills.json").write_text('{"schema_version": 2, "skills": [{}]}')
    with pytest.raises(DataError, match="schema_version"):
        SkillSet.load(tmp_path)


GOLDEN_SKILLS = Path(__file__).parents[1] / "golden" / "data" / "skills.json"


def _broken(tmp_path, edit) -> Path:
    """A copy of the golden skills.json with ``edit(data)`` applied."""
    data = json.loads(GOLDEN_SKILLS.read_text())
    edit(data)
    d = tmp_path / "skills"
    d.mkdir()
    (d / "skills.json").write_text(json.dumps(data))
    return d


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda d: d["skills"][3].pop("name"), "skill 3: field 'name' missing"),
        (lambda d: d["skills"][1].update(name=""), "skill 1: field 'name' must be a non-empty string"),
        (lambda d: d["skills"][0].pop("skill_index"), "skill 0: field 'skill_index' missing"),
        (lambda d: d["skills"][2].update(skill_index=5), "skill 2: field 'skill_index' must be its position"),
        (lambda d: d["skills"][0].update(instructions="a b"), "skill 0: field 'instructions' must be a list"),
        (lambda d: d["skills"][2].update(confidence="high"), "skill 2: field 'confidence' must be null or"),
        (
            lambda d: d["skills"][1].update(confidence={"C": 0}),
            "skill 1: field 'confidence.C' must be a number",
        ),
        (
            lambda d: d["skills"][1].update(confidence={"C": "x"}),
            "skill 1: field 'confidence.C' must be a number",
        ),
        (lambda d: d["skills"][4].update(confidence={}), "skill 4: field 'confidence.C' missing"),
        (lambda d: d["skills"].__setitem__(0, "x"), "skill 0: expected an object"),
    ],
)
def test_load_names_file_skill_and_field_of_a_bad_skills_json(tmp_path, edit, needle):
    d = _broken(tmp_path, edit)
    with pytest.raises(DataError) as e:
        SkillSet.load(d)
    assert str(e.value).startswith(f"{d / 'skills.json'}: ") and needle in str(e.value)


def test_load_accepts_the_golden_and_a_scored_skills_json(tmp_path):
    assert SkillSet.load(GOLDEN_SKILLS.parent).k == 8
    conf = {"L_val": 0.1, "H": 5.0, "L_norm": 0.0, "H_norm": 0.0, "C": 1.0, "n_val": 1}
    ss = SkillSet.load(_broken(tmp_path, lambda d: [s.update(confidence=conf) for s in d["skills"]]))
    assert ss.scored and ss.confidence(0) == 1.0
