"""Every scripted expert succeeds on >= 95% of sampled layouts, per skill family (no rendering)."""

from __future__ import annotations

from collections import defaultdict

import pytest

from hsr_curate.sim.env import TabletopEnv
from hsr_curate.sim.experts import ScriptedExpert
from hsr_curate.sim.generate import STEPS_PER_SUBTASK, episode_seed
from hsr_curate.sim.tasks import SKILLS, get_suite

SEEDS_PER_TASK = 5


def _success_rates(suite: str, seeds: int) -> dict[str, list[bool]]:
    by_family: dict[str, list[bool]] = defaultdict(list)
    envs: dict[str, TabletopEnv] = {}
    try:
        for ti, task in enumerate(get_suite(suite)):
            env = envs.get(task.scene) or envs.setdefault(task.scene, TabletopEnv(task.scene, render=False))
            for e in range(seeds):
                seed = episode_seed("eval", 99, ti, e)
                env.reset(task, seed)
                expert, ok = ScriptedExpert(env, task, seed), False
                for _ in range(STEPS_PER_SUBTASK * len(task.subtasks)):
                    _, ok = env.step(expert.act())
                    if ok:
                        break
                key = task.skill if len(task.subtasks) == 1 else "composite"
                by_family[key].append(ok)
    finally:
        for env in envs.values():
            env.close()
    return by_family


@pytest.fixture(scope="module")
def prior_rates() -> dict[str, list[bool]]:
    return _success_rates("prior", SEEDS_PER_TASK)


@pytest.mark.parametrize("family", [*SKILLS, "composite"])
def test_prior_expert_success_per_family(prior_rates, family):
    runs = prior_rates[family]
    assert len(runs) >= 6
    assert sum(runs) / len(runs) >= 0.95, f"{family}: {sum(runs)}/{len(runs)}"


def test_target_experts_succeed():
    rates = _success_rates("targets", 3)["composite"]
    assert sum(rates) / len(rates) >= 0.95, f"{sum(rates)}/{len(rates)}"
