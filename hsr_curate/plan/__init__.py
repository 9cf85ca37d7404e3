"""Plan: decompose a target instruction into candidate subtask plans and score them against skills.

Backends (:mod:`.backends`: OpenAI-compatible, local, stub; :mod:`.rules`: offline) propose raw
plans, :mod:`.parsing` repairs or rejects sloppy replies, :mod:`.scoring` applies
Score = S_sem · Π C, and :mod:`.stage` assembles PLAN.json.
"""

from hsr_curate.plan.stage import plan_instruction, read_human_plan, write_plan

__all__ = ["plan_instruction", "read_human_plan", "write_plan"]
