"""The suites as data: sizes, paraphrases, scenes, and the prior/targets relationship."""

from __future__ import annotations

from collections import Counter, defaultdict

import pytest

from hsr_curate.errors import HsrError
from hsr_curate.sim.tasks import SCENES, SKILLS, TEMPLATES, TaskSpec, get_suite, get_task, render
from hsr_curate.sim.world import OBJECTS


def test_prior_suite_shape():
    prior = get_suite("prior")
    assert len(prior) >= 40
    assert len({t.name for t in prior}) == len(prior)
    assert len({(t.scene, t.instruction) for t in prior}) == len(prior)
    assert len({t.scene for t in prior}) >= 3
    assert {s for t in prior for s in t.skills} == set(SKILLS)
    assert any(len(t.subtasks) == 2 for t in prior) and sum(len(t.subtasks) == 1 for t in prior) >= 35


def test_prior_uses_several_paraphrases_per_skill():
    """Single-skill prior instructions come from >= 2 distinct templates for every skill."""
    used = defaultdict(set)
    for t in get_suite("prior"):
        for sub in t.subtasks:
            for v in range(len(TEMPLATES[sub.skill])):
                if render(sub.skill, v, sub.obj, sub.target) == sub.instruction:
                    used[sub.skill].add(v)
    assert all(len(TEMPLATES[s]) >= 2 for s in SKILLS)
    assert all(len(used[s]) >= 2 for s in SKILLS), dict(used)


def test_targets_are_unseen_composites_of_prior_skills():
    prior, targets = get_suite("prior"), get_suite("targets")
    assert len(targets) >= 8
    prior_instr = {t.instruction for t in prior}
    prior_skills = {s for t in prior for s in t.skills}
    for t in targets:
        assert 2 <= len(t.subtasks) <= 4
        assert t.instruction not in prior_instr
        assert set(t.skills) <= prior_skills
        # decomposable by rules: every subtask's wording is a prior-style phrase, joined by "and"
        assert " and " in t.instruction
        for s in t.subtasks:
            assert any(render(s.skill, v, s.obj, s.target) == s.instruction for v in range(3)), s
    assert max(len(t.subtasks) for t in targets) >= 3


def test_world_has_enough_objects_and_fixtures():
    movable = {o for s in SCENES.values() for o in s["objects"]}
    assert len(movable) >= 8 and movable <= set(OBJECTS)
    assert len({(o.shape, o.rgba) for o in OBJECTS.values()}) == len(OBJECTS)
    fixtures = Counter(f for s in SCENES.values() for f in s["fixtures"])
    assert {"cabinet", "microwave", "stove"} <= set(fixtures)


def test_spec_round_trip_and_lookup():
    for t in get_suite("targets") + get_suite("prior")[:5]:
        assert TaskSpec.from_dict(t.to_dict()) == t
    t = get_suite("targets")[0]
    assert get_task("targets", t.name) == t
    with pytest.raises(HsrError, match="unknown suite"):
        get_suite("libero")
    with pytest.raises(HsrError, match="no task"):
        get_task("prior", "nope")
