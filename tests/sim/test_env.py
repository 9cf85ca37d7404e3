"""Env contract: shapes, determinism, predicates false at reset and true after the expert."""

from __future__ import annotations

import numpy as np

from hsr_curate.sim.env import IMAGE_KEYS, STATE_KEY, TabletopEnv
from hsr_curate.sim.experts import ScriptedExpert
from hsr_curate.sim.generate import episode_seed, rollout
from hsr_curate.sim.tasks import get_suite


def _task(name: str):
    return next(t for t in get_suite("targets") if t.name == name)


def test_observation_and_action_layout():
    task = _task("stove_on_and_pot_on_stove")
    with TabletopEnv(task.scene, image_size=32) as env:
        obs = env.reset(task, 0)
        assert obs[STATE_KEY].shape == (8,) and obs[STATE_KEY].dtype == np.float32
        for k in IMAGE_KEYS:
            assert obs[k].shape == (32, 32, 3) and obs[k].dtype == np.uint8 and obs[k].std() > 5
        a = np.zeros(7, np.float32)
        a[0] = 1.0
        obs2, success = env.step(a)
        assert not success
        assert np.isclose(obs2[STATE_KEY][0] - obs[STATE_KEY][0], 0.02, atol=1e-4)  # +x at full speed


def test_same_seed_same_episode_and_different_seeds_differ():
    task = _task("soup_and_cream_cheese_in_basket")
    with TabletopEnv(task.scene, image_size=32) as env:
        a = rollout(env, task, 11)
        b = rollout(env, task, 11)
        c = rollout(env, task, 12)
    assert a is not None and b is not None and c is not None
    np.testing.assert_array_equal(a.images[IMAGE_KEYS[0]][0], b.images[IMAGE_KEYS[0]][0])
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.images[IMAGE_KEYS[0]][0], c.images[IMAGE_KEYS[0]][0])


def test_success_false_at_reset_true_after_expert_and_fixture_states():
    targets = get_suite("targets")
    for task in targets:
        with TabletopEnv(task.scene, render=False) as env:
            env.reset(task, 3)
            assert not env.success(), task.name
            init = dict(task.init)
            if "microwave" in init:
                assert env.joint("microwave_hinge") > 1.0
            if "stove" in init:
                assert env.joint("stove_knob_slide") > 0.03
            expert = ScriptedExpert(env, task, 3)
            ok = False
            for _ in range(120 * len(task.subtasks)):
                _, ok = env.step(expert.act())
                if ok:
                    break
            assert ok, task.name
            assert env.stage == len(task.subtasks)


def test_eval_and_demo_seeds_are_disjoint():
    demo = {
        episode_seed("demo", s, t, e, a)
        for s in range(3)
        for t in range(10)
        for e in range(20)
        for a in range(2)
    }
    evals = {episode_seed("eval", s, t, e) for s in range(3) for t in range(10) for e in range(50)}
    assert not demo & evals
