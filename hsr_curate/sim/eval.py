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

from hsr_curate.config import GenerateConfig, SimEvalConfig, config_default
from hsr_curate.errors import HsrError
from hsr_curate.sim.env import IMAGE_KEYS, TabletopEnv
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
    outcomes: list[bool] = field(default_factory=list)  # per episode, in episode order

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.episodes, 1)


@dataclass
class EvalResult:
    suite: str
    seeds: list[int]
    results: list[TaskResult] = field(default_factory=list)
    seconds: float = 0.0
    steps: int = 0  # environment steps taken

    @property
    def rollouts_per_s(self) -> float:
        return sum(r.episodes for r in self.results) / max(self.seconds, 1e-9)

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
            "rollouts_per_s": self.rollouts_per_s,
            "steps_per_s": self.steps / max(self.seconds, 1e-9),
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


def policy_cameras(policy: object) -> tuple[str, ...]:
    """The cameras an environment must render for ``policy``: what it declares, else both.

    Factories (the privileged expert) and policies that declare no camera need no rendering, which
    makes a rollout ~5x cheaper.
    """
    if isinstance(policy, type) or not isinstance(policy, Policy):
        return ()
    declared = getattr(policy, "camera_keys", None)
    return tuple(declared) if declared is not None else IMAGE_KEYS


def _rollouts(
    policy,
    factory: bool,
    envs: list[TabletopEnv],
    task: TaskSpec,
    reset_seeds: list[int],
    limit: int,
    on_episode: Callable[[], None] | None,
) -> list[tuple[bool, int, float]]:
    """Every episode of ``reset_seeds`` on ``len(envs)`` environments stepped in lockstep.

    Each environment runs the next queued episode as soon as its current one ends; the policy gets
    one batched call per step for the environments that are running. An episode's outcome depends
    only on its reset seed (the policy pads its batches), not on ``len(envs)``.
    """
    n = len(envs)
    batched = not factory and n > 1
    if batched and not hasattr(policy, "act_batch"):
        raise HsrError(f"--num-envs {n}: this policy has no batched inference (act_batch); use --num-envs 1")
    results: list[tuple[bool, int, float] | None] = [None] * len(reset_seeds)
    queue = list(range(len(reset_seeds)))
    episode: list[int | None] = [None] * n
    steps = [0] * n
    obs: list[dict | None] = [None] * n
    pols: list = [None] * n
    if batched:
        policy.reset_slots(n)

    def start(i: int) -> None:
        if not queue:
            episode[i] = None
            return
        e = queue.pop(0)
        episode[i], steps[i] = e, 0
        obs[i] = envs[i].reset(task, reset_seeds[e])
        if factory:
            pols[i] = policy(envs[i], task, reset_seeds[e])
        elif batched:
            policy.reset_slot(i)
        else:
            policy.reset()

    for i in range(n):
        start(i)
    images = bool(envs[0].cameras)
    while True:
        active = [i for i in range(n) if episode[i] is not None]
        if not active:
            break
        if batched:
            actions = policy.act_batch(active, [obs[i] for i in active], [task.instruction] * len(active))
        else:
            actions = [(pols[i] if factory else policy).act(obs[i], task.instruction) for i in active]
        for i, a in zip(active, actions, strict=True):
            obs[i], success = envs[i].step(a, images=images)
            steps[i] += 1
            if success or steps[i] >= limit:
                stage = 1.0 if success else envs[i].stage / len(task.subtasks)
                results[episode[i]] = (bool(success), steps[i], stage)
                if on_episode:
                    on_episode()
                start(i)
    return [r for r in results if r is not None]


def evaluate(
    policy: Policy | Callable[[TabletopEnv, TaskSpec, int], Policy],
    suite: str = config_default(SimEvalConfig, "suite"),
    tasks: list[str] | None = None,
    episodes: int = config_default(SimEvalConfig, "episodes"),
    seeds: list[int] | tuple[int, ...] = tuple(config_default(SimEvalConfig, "seeds")),
    image_size: int = config_default(GenerateConfig, "image_size"),
    max_steps: int | None = None,
    on_episode: Callable[[], None] | None = None,
    num_envs: int = config_default(SimEvalConfig, "num_envs"),
) -> EvalResult:
    """Success of ``policy`` on each task of ``suite`` (or ``tasks``) for each seed.

    ``policy`` is a :class:`Policy`, or a factory ``(env, task, reset_seed) -> Policy`` for
    policies bound to the simulator (the scripted expert used to validate the benchmark).
    ``max_steps`` defaults to 120 per subtask. ``on_episode`` is called after each rollout.
    ``num_envs`` environments are stepped in lockstep with one batched policy call per step
    (policies with ``act_batch``); per-episode outcomes are the same for every ``num_envs``.
    Cameras are rendered only when the policy reads them.
    """
    if num_envs < 1:
        raise HsrError(f"--num-envs: must be at least 1 (got {num_envs})")
    t0 = time.perf_counter()
    index = {t.name: i for i, t in enumerate(get_suite(suite))}
    specs = select_tasks(suite, tasks)
    out = EvalResult(suite, list(seeds))
    factory = isinstance(policy, type) or not isinstance(policy, Policy)
    cams = policy_cameras(policy)
    envs: dict[str, list[TabletopEnv]] = {}
    try:
        for seed in seeds:
            for task in specs:
                pool = envs.setdefault(task.scene, [])
                while len(pool) < min(num_envs, episodes):
                    pool.append(TabletopEnv(task.scene, image_size, cameras=cams))
                limit = max_steps or STEPS_PER_SUBTASK * len(task.subtasks)
                rs = [episode_seed("eval", seed, index[task.name], e) for e in range(episodes)]
                runs = _rollouts(
                    policy, factory, pool[: min(num_envs, episodes)], task, rs, limit, on_episode
                )
                out.steps += sum(n for _, n, _ in runs)
                out.results.append(
                    TaskResult(
                        task.name,
                        task.instruction,
                        seed,
                        episodes,
                        sum(ok for ok, _, _ in runs),
                        float(np.mean([n for _, n, _ in runs])),
                        float(np.mean([p for _, _, p in runs])),
                        outcomes=[bool(ok) for ok, _, _ in runs],
                    )
                )
    finally:
        for pool in envs.values():
            for env in pool:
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
