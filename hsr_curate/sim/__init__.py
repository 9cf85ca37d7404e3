"""The embedded MuJoCo tabletop benchmark: suites (``tasks``), world, scripted experts, env,
dataset generation, closed-loop evaluation. Heavy imports (mujoco, lerobot) stay inside modules."""

from hsr_curate.sim.tasks import SKILLS, Subtask, TaskSpec, get_suite, get_task

__all__ = ["SKILLS", "Subtask", "TaskSpec", "get_suite", "get_task"]
