import json
from dataclasses import fields

import pytest

from hsr_curate.cli import main
from hsr_curate.plan.stage import PlanResult


def _plan(capsys, *args):
    main(["plan", *args, "--json"])
    return json.loads(capsys.readouterr().out)


def test_rules_plan_json_contract(capsys, tmp_path, skills_dir):
    out = tmp_path / "PLAN.json"
    doc = _plan(
        capsys,
        "put the white mug in the microwave and close it",
        "--skills",
        str(skills_dir),
        "--out",
        str(out),
    )
    assert set(doc) >= {"chosen", "candidates", "planner", "model", "prompt_hash", "mode", "unscored_skills"}
    # --json is the stage's PlanResult.document(): PLAN.json, every field of the result but ``out``
    assert list(doc) == [f.name for f in fields(PlanResult) if f.name != "out"]
    assert doc == json.loads(out.read_text())
    assert doc["planner"] == "rules" and doc["mode"] == "hsr" and doc["unscored_skills"] is True
    assert doc["chosen"] == doc["candidates"][0]
    st = doc["chosen"]["subtasks"]
    assert [s["instruction"] for s in st] == ["put the white mug in the microwave", "close the microwave"]
    assert set(st[0]) == {"instruction", "skill_index", "skill_similarity", "confidence"}
    assert all(0 < p["semantic_score"] <= 1 for p in doc["candidates"])
    with pytest.raises(SystemExit) as e:
        main(["plan", "x", "--skills", str(skills_dir), "--out", str(out)])
    assert e.value.code == 2


def test_scored_skills_drive_the_choice(capsys, tmp_path, skills_dir):
    import shutil

    from hsr_curate.skills.skillset import SkillSet, update_confidence

    instr = "put both the alphabet soup and the tomato sauce in the basket"
    unscored = _plan(capsys, instr, "--skills", str(skills_dir), "--out", str(tmp_path / "u.json"))
    assert len(unscored["chosen"]["subtasks"]) == 2
    d = tmp_path / "scored"
    shutil.copytree(skills_dir, d)
    ss = SkillSet.load(d)
    put = int(ss.assign(["put the ketchup in the basket"])[0][0])
    conf = {
        i: {"L_val": 0, "H": 0, "L_norm": 0, "H_norm": 0, "C": 0.1 if i == put else 0.9, "n_val": 1}
        for i in range(ss.k)
    }
    update_confidence(d, conf)
    doc = _plan(capsys, instr, "--skills", str(d), "--out", str(tmp_path / "p.json"))
    assert doc["unscored_skills"] is False
    for p in doc["candidates"]:
        expect = p["semantic_score"]
        for s in p["subtasks"]:
            expect *= s["confidence"]
        assert p["score"] == pytest.approx(expect, abs=1e-5)
    # a very unreliable skill needed twice costs C^2 (0.01), more than merging the clauses costs
    # (MERGE_PENALTY = 0.2 on S_sem): the one-step plan now wins
    assert len(doc["chosen"]["subtasks"]) == 1


def test_human_plan_and_llm_mode(capsys, tmp_path, skills_dir):
    hp = tmp_path / "human.yaml"
    hp.write_text("- open the microwave\n- put the red mug in the microwave\n")
    doc = _plan(
        capsys,
        "put the red mug in the microwave",
        "--skills",
        str(skills_dir),
        "--human-plan",
        str(hp),
        "--out",
        str(tmp_path / "h.json"),
    )
    assert doc["planner"] == "human" and len(doc["candidates"]) == 1
    assert doc["chosen"]["subtasks"][1]["instruction"] == "put the red mug in the microwave"
    doc = _plan(
        capsys, "turn on the stove and put the pot on it", "--mode", "llm", "--out", str(tmp_path / "l.json")
    )
    assert doc["mode"] == "llm" and doc["chosen"]["subtasks"][0]["skill_index"] is None


def test_bad_requests(capsys, tmp_path, skills_dir):
    for args, msg in [
        (["turn on the stove", "--out", str(tmp_path / "a.json")], "needs --skills"),
        (
            ["turn on the stove", "--skills", str(tmp_path / "none"), "--out", str(tmp_path / "b.json")],
            "not found",
        ),
        (["turn on the stove", "--mode", "bogus", "--out", str(tmp_path / "c.json")], "mode"),
        (
            ["turn on the stove", "--planner", "local", "--mode", "llm", "--out", str(tmp_path / "d.json")],
            "--model",
        ),
    ]:
        with pytest.raises(SystemExit) as e:
            main(["plan", *args])
        assert e.value.code == 2 and msg in capsys.readouterr().err


def _edited_skills(tmp_path, skills_dir, edit):
    d = tmp_path / "edited"
    d.mkdir()
    data = json.loads((skills_dir / "skills.json").read_text())
    edit(data["skills"])
    (d / "skills.json").write_text(json.dumps(data))
    return d


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda sk: sk[3].pop("name"), "skill 3: field 'name' missing"),
        # a confidence that is not score's object used to pass as "unscored" (C = 1), exit 0
        (lambda sk: sk[2].update(confidence="high"), "skill 2: field 'confidence'"),
    ],
)
def test_plan_refuses_a_bad_skills_json_in_one_line(tmp_path, skills_dir, edit, needle):
    from _helpers import invoke

    d = _edited_skills(tmp_path, skills_dir, edit)
    r = invoke(
        "plan", "put the white mug in the microwave", "--skills", str(d), "--out", str(tmp_path / "P.json")
    )
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: {d / 'skills.json'}: ") and needle in lines[0], lines[0]
    assert "KeyError" not in r.stderr and not (tmp_path / "P.json").exists()
