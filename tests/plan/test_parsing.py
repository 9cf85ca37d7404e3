import pytest

from hsr_curate.plan.parsing import extract_json, parse_plans


@pytest.mark.parametrize(
    "reply",
    [
        '{"plans": [{"subtasks": ["a", "b"], "score": 0.9}]}',
        'Sure! Here you go:\n```json\n{"plans": [{"subtasks": ["a", "b"], "score": 0.9}]}\n```\nGood luck.',
        'plans follow {"plans": [{"subtasks": ["a", "b"], "score": 0.9},]} trailing text',
        '[{"steps": ["1. a", "2. b."], "confidence": "90%"}]',
    ],
)
def test_reply_shapes_are_read(reply):
    plans, rejected = parse_plans(reply)
    assert [p.subtasks for p in plans] == [["a", "b"]] and rejected == []
    assert plans[0].semantic_score == pytest.approx(0.9)


def test_missing_scores_duplicates_and_empty_plans():
    reply = """{"plans": [
        {"subtasks": ["open the drawer", "put the bowl in the drawer"], "score": 0.8},
        {"subtasks": ["Open the drawer", "put the bowl  in the drawer"], "score": 0.99},
        {"subtasks": [], "score": 0.7},
        {"subtasks": ["put the bowl in the drawer"]},
        {"score": 0.5},
        "nonsense",
        {"subtasks": ["close the drawer", {"instruction": "turn on the stove"}, 3], "score": 0.4}
    ]}"""
    plans, rejected = parse_plans(reply)
    assert [p.index for p in plans] == [0, 3, 6]
    assert plans[1].semantic_score == 0.4 and "missing or invalid score" in plans[1].repairs
    assert plans[2].subtasks == ["close the drawer", "turn on the stove"]
    reasons = {r["index"]: r["reason"] for r in rejected}
    assert reasons[1] == "duplicate of plan 0" and reasons[2] == "empty plan"
    assert "no list of subtasks" in reasons[4] and "str" in reasons[5]


@pytest.mark.parametrize("reply", ["", "I cannot help with that.", "{not json", '{"answer": 42}', None])
def test_garbage_is_rejected_not_raised(reply):
    plans, rejected = parse_plans(reply)
    assert plans == [] and rejected and rejected[0]["reason"]


def test_extract_json_ignores_braces_in_strings():
    assert extract_json('x {"a": "}{", "b": [1]} y') == {"a": "}{", "b": [1]}


def test_max_plans():
    plans, rejected = parse_plans([["a"], ["b"], ["c"]], max_plans=2)
    assert len(plans) == 2 and rejected[0]["reason"].startswith("beyond")
