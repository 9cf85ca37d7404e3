"""``retrieve()``: inputs in, a new retrieval directory out (atomic), for one or every target task."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from hsr_curate.config import RetrieveConfig
from hsr_curate.console import info
from hsr_curate.data import open_dataset
from hsr_curate.data.compat import check_comparable
from hsr_curate.fsutil import atomic_dir
from hsr_curate.retrieve.base import RetrievalContext, finish_rows
from hsr_curate.retrieve.inputs import (
    check_plan_skills,
    choose_tasks,
    load_demos,
    load_episode_skills,
    load_plan,
    plan_skills,
    plan_skills_dir,
    slug,
)
from hsr_curate.retrieve.methods import get_method
from hsr_curate.retrieve.outputs import write_outputs

#: what every method's retrieval depends on: the candidate pool's failure rule, and whether data was copied
COMMON_FIELDS = ("include_failures", "no_copy")


def method_parameters(cfg: RetrieveConfig) -> dict:
    """The retrieval.json / card parameters of ``cfg.method``: the settings it read, no others."""
    out: dict = {"method": cfg.method}
    for k in dict.fromkeys((*get_method(cfg.method).reads(cfg), *COMMON_FIELDS)):
        v = getattr(cfg, k)
        out[k] = v.model_dump() if hasattr(v, "model_dump") else (list(v) if isinstance(v, tuple) else v)
    return out


@dataclass(frozen=True)
class RetrieveResult:
    """What ``retrieve`` wrote; ``--json`` prints it (hsr_curate.console.print_json)."""

    out: Path
    tasks: list[dict]  # per target task: its retrieval.json summary plus ``dir`` (where it went)
    report: dict | None = None  # the retrieved-data report, when the verb wrote one (--report)


def retrieve(
    prior: str | Path,
    target: str | Path,
    out: str | Path,
    cfg: RetrieveConfig | None = None,
    plan: Path | None = None,
    target_task: str | None = None,
    all_tasks: bool = False,
    mapping: str | None = None,
    overwrite: bool = False,
    prior_revision: str | None = None,
    skills: Path | None = None,
    instruction_keys: list[str] | None = None,
    success_key: str | None = None,
) -> RetrieveResult:
    """Run ``cfg.method`` and write OUT (one ``OUT/<task-slug>/`` per task with ``all_tasks``).

    ``instruction_keys`` / ``success_key`` override the mapping's for the prior (variants ranked by
    the language stage; the flag that keeps failures out of the candidate pool).
    Returns ``{"out": ..., "tasks": [retrieval.json summary per task]}``.
    """
    cfg = cfg or RetrieveConfig()
    method = get_method(cfg.method)
    src_prior = open_dataset(
        prior, revision=prior_revision, mapping=mapping, instruction_keys=instruction_keys,
        success_key=success_key,
    )  # fmt: skip
    src_target = open_dataset(target, mapping=mapping)
    notes = check_comparable(src_prior, src_target, mapping_given=mapping is not None)
    tasks = choose_tasks(src_target, target_task, all_tasks)
    parameters = method_parameters(cfg)
    results = []
    out = Path(out)
    inputs = (prior, target, plan, skills)
    with atomic_dir(out, overwrite=overwrite, inputs=inputs) as tmp:
        for task in tasks:
            t0 = time.perf_counter()
            # non-decomposing methods ignore the subtasks for selection; br/iwr/strap size budgets by them
            subtasks, plan_data, plan_path = load_plan(plan, task)
            gate = cfg.skill_gate and plan_data is not None and method.decomposes and cfg.decompose
            skills_dir = plan_skills_dir(skills, plan_data, plan_path) if gate else None
            check_plan_skills(plan_data, plan_path, skills_dir)
            if plan_data is not None:
                # resolved: readers of retrieval.json (publish's card) do not share this cwd
                plan_data = {**plan_data, "_path": str(Path(plan_path).resolve()), "_skills_dir": skills_dir}
            demos = load_demos(src_target, task)
            ctx = RetrievalContext(src_prior, src_target, demos, cfg, subtasks, plan_data)
            # cluster gives no skill to an episode without an instruction: only those that rank need one
            needed = ctx.language_episodes["episode_index"] if skills_dir is not None else None
            ctx.episode_skills, k = load_episode_skills(skills_dir, src_prior, needed)
            ctx.subtask_skills = plan_skills(plan_data, plan_path, k)
            sel = method.select(ctx)
            per_query = sel.stats.get("per_query", [])
            # the gate as it ran: on only where some subtask was actually restricted to its skill
            if "skill_gate" in parameters:
                parameters["skill_gate"] = any(q.get("skill_gated") for q in per_query)
            rows = finish_rows(sel.rows, ctx, sel.stats.get("queries", []))
            t_select = time.perf_counter() - t0
            dest = tmp / slug(task) if all_tasks else tmp
            dest.mkdir(parents=True, exist_ok=True)
            summ = write_outputs(ctx, method, sel, rows, dest, dict(parameters), cfg.no_copy)
            summ["timing_s"] = {"select": round(t_select, 3), "total": round(time.perf_counter() - t0, 3)}
            summ["notes"] = notes
            summ["mapping"] = str(mapping) if mapping is not None else None  # train honours it (fps)
            (dest / "retrieval.json").write_text(_dumps(summ))
            final = summ["stages"][summ["final_stage"]]
            info(f"{method.name} '{task}': {final['frames']} frames from {final['episodes']} prior episodes")
            results.append({**summ, "dir": str(out / dest.relative_to(tmp)) if dest != tmp else str(out)})
    return RetrieveResult(out=out, tasks=results)


def _dumps(obj) -> str:
    from hsr_curate.console import dumps

    return dumps(obj)
