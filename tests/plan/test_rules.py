import pytest

from hsr_curate.plan.rules import RulesPlanner, candidate_plans

LIBERO10 = [
    (
        "put both the alphabet soup and the tomato sauce in the basket",
        ["put the alphabet soup in the basket", "put the tomato sauce in the basket"],
    ),
    (
        "put both the cream cheese box and the butter in the basket",
        ["put the cream cheese box in the basket", "put the butter in the basket"],
    ),
    ("turn on the stove and put the moka pot on it", ["turn on the stove", "put the moka pot on the stove"]),
    (
        "put the black bowl in the bottom drawer of the cabinet and close it",
        ["put the black bowl in the bottom drawer of the cabinet", "close the bottom drawer of the cabinet"],
    ),
    (
        "put the white mug on the left plate and put the yellow and white mug on the right plate",
        ["put the white mug on the left plate", "put the yellow and white mug on the right plate"],
    ),
    (
        "pick up the book and place it in the back compartment of the caddy",
        ["pick up the book and place it in the back compartment of the caddy"],
    ),
    (
        "put both moka pots on the stove",
        ["put one moka pot on the stove", "put the other moka pot on the stove"],
    ),
    (
        "put the yellow and white mug in the microwave and close it",
        ["put the yellow and white mug in the microwave", "close the microwave"],
    ),
    (
        "open the top drawer of the cabinet and put the bowl inside",
        ["open the top drawer of the cabinet", "put the bowl inside the top drawer of the cabinet"],
    ),
    (
        "open the microwave, then put the red mug in the microwave and close it",
        ["open the microwave", "put the red mug in the microwave", "close the microwave"],
    ),
    ("turn on the stove", ["turn on the stove"]),
]


@pytest.mark.parametrize("instruction,expected", LIBERO10)
def test_stated_decomposition(instruction, expected):
    assert candidate_plans(instruction)[0][0] == expected


def test_several_candidates_including_merged_and_reordered():
    cands = [c for c, _ in candidate_plans("put both the alphabet soup and the tomato sauce in the basket")]
    assert ["put the tomato sauce in the basket", "put the alphabet soup in the basket"] in cands
    assert ["put both the alphabet soup and the tomato sauce in the basket"] in cands
    # dependent steps are never swapped: you cannot close the microwave before putting the mug in
    for c in candidate_plans("put the white mug in the microwave and close it"):
        assert c[0][0] != "close the microwave"


def test_rules_planner_against_skills(skills_dir):
    from hsr_curate.skills.skillset import SkillSet

    ss = SkillSet.load(skills_dir)
    prop = RulesPlanner(ss).propose("turn on the stove and put the pot on it", n=10)
    assert prop.plans[0].subtasks == ["turn on the stove", "put the pot on the stove"]
    assert all(0 < p.semantic_score <= 1 for p in prop.plans)
    again = RulesPlanner(ss).propose("turn on the stove and put the pot on it", n=10)
    assert [p.subtasks for p in again.plans] == [p.subtasks for p in prop.plans]
    assert len(RulesPlanner(ss).propose("turn on the stove and put the pot on it", n=1).plans) == 1


def test_benchmark_targets_map_to_their_true_skills(skills_dir):
    """Every target of the embedded benchmark: the stated split, each subtask on its true skill family."""
    from collections import Counter

    from hsr_curate.sim.tasks import get_suite
    from hsr_curate.skills.skillset import SkillSet

    ss = SkillSet.load(skills_dir)
    truth = {t.instruction: t.skills[0] for t in get_suite("prior")}
    family = [Counter(truth[i] for i in s["instructions"]).most_common(1)[0][0] for s in ss.skills]
    for t in get_suite("targets"):
        subs = candidate_plans(t.instruction)[0][0]
        assert len(subs) == len(t.subtasks), (t.instruction, subs)
        idx, _ = ss.assign(subs)
        assert [family[i] for i in idx] == [st.skill for st in t.subtasks], (t.instruction, subs)
