"""Closed-loop evaluation: roll a policy out on a suite's tasks, success rate per task x seed.

Each (seed, task, episode) gets its own reset seed from the "eval" namespace, disjoint from the
seeds demonstrations are generated with, so a policy is never scored on a training layout.
``expert`` policies (privileged, they read the simulator) exist only to check the benchmark itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from hsr_curate.sim.env import TabletopEnv
from hsr_curate.sim.generate import STEPS_PER_SUBTASK, episode_seed
from hsr_curate.sim.policy import Policy
from hsr_curate.sim.tasks import TaskSpec, get_suite, select_tasks


@dataclass
class TaskResult:
    task: str
    instruction: str
    seed: int
    episodes: int
    successes: int
    mean_steps: float
    progress: float = 0.0  # mean fraction of subtasks achieved (in order): partial credit on composites

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.episodes, 1)


@dataclass
class EvalResult:
    suite: str
    seeds: list[int]
    results: list[TaskResult] = field(default_factory=list)
    seconds: float = 0.0

    def per_task(self) -> dict[str, dict[str, float]]:
        """task -> mean and std (over seeds) of the success rate, and mean subtask progress."""
        out: dict[str, dict[str, float]] = {}
        for name in dict.fromkeys(r.task for r in self.results):
            rates = np.array([r.success_rate for r in self.results if r.task == name])
            prog = np.array([r.progress for r in self.results if r.task == name])
            out[name] = {
                "mean": float(rates.mean()),
                "std": float(rates.std()),
                "progress": float(prog.mean()),
            }
        return out

    @property
    def mean(self) -> float:
        """Average over tasks of the per-task mean success rate."""
        pt = self.per_task()
        return float(np.mean([v["mean"] for v in pt.values()])) if pt else 0.0

    @property
    def std(self) -> float:
        """Std over seeds of the task-averaged success rate."""
        per_seed = [np.mean([r.success_rate for r in self.results if r.seed == s]) for s in self.seeds]
        return float(np.std(per_seed)) if per_seed else 0.0

    def to_dict(self) -> dict:
        return {
            "suite": self.suite,
            "seeds": self.seeds,
            "mean": self.mean,
            "std": self.std,
            "per_task": self.per_task(),
            "results": [asdict(r) | {"success_rate": r.success_rate} for r in self.results],
            "seconds": self.seconds,
        }


def run_episode(
    env: TabletopEnv,
    policy: Policy,
    task: TaskSpec,
    reset_seed: int,
    max_steps: int,
) -> tuple[bool, int, float]:
    """One rollout; (success, steps, fraction of subtasks achieved)."""
    obs = env.reset(task, reset_seed)
    policy.reset()
    n = len(task.subtasks)
    for t in range(max_steps):
        obs, success = env.step(policy.act(obs, task.instruction))
        if success:
            return True, t + 1, 1.0
    return False, max_steps, env.stage / n


def evaluate(
    policy: Policy | Callable[[TabletopEnv, TaskSpec, int], Policy],
    suite: str = "targets",
    tasks: list[str] | None = None,
    episodes: int = 50,
    seeds: list[int] | tuple[int, ...] = (0, 1, 2),
    image_size: int = 64,
    max_steps: int | None = None,
    on_episode: Callable[[], None] | None = None,
) -> EvalResult:
    """Success of ``policy`` on each task of ``suite`` (or ``tasks``) for each seed.

    ``policy`` is a :class:`Policy`, or a factory ``(env, task, reset_seed) -> Policy`` for
    policies bound to the simulator (the scripted expert used to validate the benchmark).
    ``max_steps`` defaults to 120 per subtask. ``on_episode`` is called after each rollout.
    """
    t0 = time.perf_counter()
    index = {t.name: i for i, t in enumerate(get_suite(suite))}
    specs = select_tasks(suite, tasks)
    out = EvalResult(suite, list(seeds))
    envs: dict[str, TabletopEnv] = {}
    factory = isinstance(policy, type) or not isinstance(policy, Policy)
    try:
        for seed in seeds:
            for task in specs:
                env = envs.get(task.scene) or envs.setdefault(task.scene, TabletopEnv(task.scene, image_size))
                limit = max_steps or STEPS_PER_SUBTASK * len(task.subtasks)
                wins, steps, prog = 0, [], []
                for e in range(episodes):
                    rs = episode_seed("eval", seed, index[task.name], e)
                    pol = policy(env, task, rs) if factory else policy  # type: ignore[operator]
                    ok, n, p = run_episode(env, pol, task, rs, limit)
                    wins += ok
                    steps.append(n)
                    prog.append(p)
                    if on_episode:
                        on_episode()
                out.results.append(
                    TaskResult(
                        task.name,
                        task.instruction,
                        seed,
                        episodes,
                        wins,
                        float(np.mean(steps)),
                        float(np.mean(prog)),
                    )
                )
    finally:
        for env in envs.values():
            env.close()
    out.seconds = time.perf_counter() - t0
    return out


class ExpertPolicy:
    """The scripted expert behind the Policy protocol. Privileged: it reads the simulator state of
    the env it is bound to (ignores ``obs``). For validating the benchmark, not a baseline."""

    def __init__(self, env: TabletopEnv, task: TaskSpec, seed: int) -> None:
        from hsr_curate.sim.experts import ScriptedExpert

        self.env, self.task, self.seed = env, task, seed
        self._expert = ScriptedExpert(env, task, seed)

    def reset(self) -> None:
        from hsr_curate.sim.experts import ScriptedExpert

        self._expert = ScriptedExpert(self.env, self.task, self.seed)

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        return self._expert.act()
