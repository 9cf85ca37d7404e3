"""The plan check: weak skill matches, dangling pronouns and repeats end up in PLAN.json and the exit code."""

import json

from hsr_curate.cli import main
from hsr_curate.plan.check import check_plan, flagged_subtasks


def _st(text, sim=None, idx=None):
    return {"instruction": text, "skill_index": idx, "skill_similarity": sim, "confidence": None}


def test_check_plan_flags_each_problem_once():
    subs = [
        _st("open the drawer", 0.93, 0),
        _st("rinse the cup", 0.31, 1),
        _st("close it", 0.9, 0),
        _st("Open the drawer.", 0.93, 0),
    ]
    w = check_plan(subs, 0.7, ["open drawer", "put … in …"])
    assert len(w) == 3, w
    assert "'rinse the cup'" in w[0] and "'put … in …'" in w[0] and "0.31 < 0.70" in w[0]
    assert "'it' refers to nothing" in w[1]
    assert "repeats subtask 1" in w[2]
    assert flagged_subtasks(w) == {2, 3, 4}
    assert check_plan([_st("open the drawer", 0.93, 0)], 0.7) == []
    assert check_plan([_st("rinse the cup")], 0.7) == []  # no skills (mode llm): nothing to compare


def _plan(capsys, *args):
    """(exit code, stdout, stderr) of one ``plan`` run."""
    code = 0
    try:
        main(["plan", *args])
    except SystemExit as e:
        code = e.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_clean_plan_has_empty_warnings(capsys, tmp_path, skills_dir):
    main(
        [
            "plan",
            "turn on the stove and put the pot on it",
            "--skills",
            str(skills_dir),
            "--out",
            str(tmp_path / "p.json"),
        ]
    )
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["warnings"] == [] and "nothing flagged" in out
    from hsr_curate.skills.skillset import SkillSet

    assert doc["skills_definition"] == SkillSet.load(skills_dir).definition  # checked by retrieve
    code, _, _ = _plan(capsys, "turn on the stove", "--skills", str(skills_dir), "--check")
    assert code == 0


def test_flagged_plan_in_json_table_and_exit_code(capsys, tmp_path, skills_dir):
    instr = "unzip the bag and put the stapler in it"
    out = tmp_path / "PLAN.json"
    code, text, err = _plan(capsys, instr, "--skills", str(skills_dir), "--out", str(out), "--check")
    assert code == 1
    doc = json.loads(out.read_text())
    assert set(doc) >= {
        "chosen",
        "candidates",
        "planner",
        "model",
        "prompt_hash",
        "mode",
        "rejected",
        "warnings",
    }
    assert [s["instruction"] for s in doc["chosen"]["subtasks"]] == [
        "unzip the bag",
        "put the stapler in the bag",
    ]
    assert any("'unzip the bag' matches no skill" in w for w in doc["warnings"]), doc["warnings"]
    assert "⚠ unzip the bag" in text and "matches no skill" in text  # marked in the table, listed below it
    assert "warning:" in err  # every plan warns, --check or not
    # --check without --out only checks; the threshold is a flag
    code, _, _ = _plan(
        capsys, instr, "--skills", str(skills_dir), "--check", "--min-skill-similarity", "-1", "--json"
    )
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["PLAN.json"]


def test_out_is_required_without_check(capsys, skills_dir):
    code, _, err = _plan(capsys, "turn on the stove", "--skills", str(skills_dir))
    assert code == 2 and "--out" in err


def test_dangling_pronoun_of_a_human_plan(capsys, tmp_path, skills_dir):
    hp = tmp_path / "human.yaml"
    hp.write_text("- put the bowl in the microwave\n- close it\n- close it\n")
    code, text, _ = _plan(
        capsys,
        "put the bowl in the microwave and close it",
        "--skills",
        str(skills_dir),
        "--human-plan",
        str(hp),
        "--check",
        "--json",
    )
    doc = json.loads(text)
    w = doc["warnings"]
    assert code == 1 and flagged_subtasks(w) == {2, 3}, w
    assert "subtask 2 'close it': 'it' refers to nothing in the subtask" in w
    assert "subtask 3 'close it' repeats subtask 2" in w
