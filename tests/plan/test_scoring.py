import numpy as np
import pytest

from hsr_curate.plan.parsing import RawPlan
from hsr_curate.plan.scoring import normalise_semantic, score_plans


class FakeSkills:
    """assign by lookup; confidences chosen by hand."""

    skill_of = {"a": 0, "b": 1, "ab": 2}
    conf = {0: 0.9, 1: 0.5, 2: 0.3}
    scored = True

    def assign(self, texts):
        return np.array([self.skill_of[t] for t in texts]), np.full(len(texts), 0.8, dtype=np.float32)

    def confidence(self, i):
        return self.conf[i]


def test_normalise():
    assert normalise_semantic([8, 4, 2]) == [1.0, 0.5, 0.25]
    assert normalise_semantic([0.0, 0.0]) == [1.0, 1.0]
    assert min(normalise_semantic([1.0, 0.0])) > 0


def test_score_is_semantic_times_product_of_confidences():
    plans = [RawPlan(["a", "b"], 0.8, 0), RawPlan(["ab"], 0.4, 1), RawPlan(["b", "a"], 0.2, 2)]
    out = score_plans(plans, FakeSkills())
    by_first = {tuple(s["instruction"] for s in p["subtasks"]): p for p in out}
    # S_sem = [1, .5, .25]; Score = 1*.9*.5 = .45, .5*.3 = .15, .25*.5*.9 = .1125
    assert by_first[("a", "b")]["score"] == pytest.approx(0.45)
    assert by_first[("ab",)]["score"] == pytest.approx(0.15)
    assert by_first[("b", "a")]["score"] == pytest.approx(0.1125)
    assert [p["score"] for p in out] == sorted((p["score"] for p in out), reverse=True)
    assert out[0]["subtasks"][1] == {
        "instruction": "b",
        "skill_index": 1,
        "skill_similarity": 0.8,
        "confidence": 0.5,
    }


def test_confidence_can_flip_the_choice_and_ties_keep_planner_order():
    plans = [RawPlan(["a", "b"], 0.7, 0), RawPlan(["ab"], 0.9, 1)]  # .7/.9*.45 = .35 > 1*.3
    assert [s["instruction"] for s in score_plans(plans, FakeSkills())[0]["subtasks"]] == ["a", "b"]
    assert score_plans(plans, FakeSkills(), use_confidence=False)[0]["subtasks"][0]["instruction"] == "ab"
    tie = [RawPlan(["b"], 1.0, 0), RawPlan(["b"], 1.0, 1)]
    assert [p["semantic_score"] for p in score_plans(tie, FakeSkills())] == [1.0, 1.0]
