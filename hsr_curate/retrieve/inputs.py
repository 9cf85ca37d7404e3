"""Checked inputs of a retrieval: compatible prior/target, the target task's demos, the plan.

Every problem a user can cause ends here as one :class:`~hsr_curate.errors.HsrError` line naming
the file and field, before any training or copying starts.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from hsr_curate.console import warn
from hsr_curate.data import Source
from hsr_curate.errors import DataError, HsrError
from hsr_curate.retrieve.base import TargetDemos


def slug(text: str, max_len: int = 80) -> str:
    """A directory name for a task instruction."""
    s = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
    return (s[:max_len].rstrip("_")) or "task"


def target_tasks(target: Source) -> list[str]:
    """Distinct instructions of the target's episodes, in first-appearance order."""
    return list(dict.fromkeys(target.episodes["task"].astype(str)))


def choose_tasks(target: Source, target_task: str | None, all_tasks: bool) -> list[str]:
    tasks = target_tasks(target)
    if target_task is not None:
        if target_task not in tasks:
            raise HsrError(f"--target-task: '{target_task}' is not a task of {target.root}; tasks: {tasks}")
        return [target_task]
    if all_tasks or len(tasks) == 1:
        return tasks
    listing = "; ".join(f"'{t}'" for t in tasks)
    raise HsrError(
        f"{target.root}: target has {len(tasks)} tasks; "
        f"pick one with --target-task or use --all-tasks: {listing}"
    )


def load_demos(target: Source, task: str) -> TargetDemos:
    eps = target.episodes
    sel = eps[eps["tasks"].map(lambda ts: task in ts) | (eps["task"] == task)]
    episodes = [int(e) for e in sel["episode_index"]]
    if not episodes or int(sel["length"].sum()) == 0:
        raise DataError(f"{target.root}: target task '{task}' has no frames")
    d = target.read_lowdim(("state", "action"), episodes=episodes)
    if len(d["state"]) == 0:
        raise DataError(f"{target.root}/data: no frames for target task '{task}'")
    return TargetDemos(task, episodes, d["state"], d["action"], d["episode_index"], d["frame_index"])


# ---- PLAN.json -----------------------------------------------------------------------------------
def _plan_file(plan: Path, task: str) -> Path:
    """``plan`` itself, or, for a directory, ``<dir>/<slug>/PLAN.json`` or ``<dir>/<slug>.json``."""
    if plan.is_dir():
        for cand in (plan / slug(task) / "PLAN.json", plan / f"{slug(task)}.json", plan / "PLAN.json"):
            if cand.is_file():
                return cand
        raise HsrError(f"{plan}: no PLAN.json for task '{task}' (looked for {slug(task)}/PLAN.json)")
    if not plan.is_file():
        raise HsrError(f"{plan}: plan file not found")
    return plan


def load_plan(plan: Path | None, task: str) -> tuple[list[str], dict | None, Path | None]:
    """The chosen plan's subtask instructions (documented PLAN.json fields only)."""
    if plan is None:
        return [], None, None
    if not Path(plan).exists():
        raise HsrError(f"{plan}: plan file not found")
    path = _plan_file(Path(plan), task)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise HsrError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from e
    except (OSError, ValueError) as e:
        raise HsrError(f"{path}: not valid JSON ({e.__class__.__name__})") from e
    chosen = data.get("chosen") if isinstance(data, dict) else None
    subs = chosen.get("subtasks") if isinstance(chosen, dict) else None
    if not isinstance(subs, list) or not subs:
        raise HsrError(f"{path}: field 'chosen.subtasks' is missing or empty")
    texts = []
    for i, s in enumerate(subs):
        text = s.get("instruction") if isinstance(s, dict) else None
        if not isinstance(text, str) or not text.strip():
            raise HsrError(f"{path}: field 'chosen.subtasks[{i}].instruction' is missing or empty")
        texts.append(text.strip())
    for key in ("instruction", "target", "task"):
        stated = data.get(key)
        if isinstance(stated, str) and stated.strip() and stated.strip() != task:
            warn(f"{path}: plan is for '{stated}', retrieving for '{task}'")
            break
    return texts, data, path


def plan_skills(
    plan: dict | None, plan_path: Path | None = None, known: set[int] | None = None
) -> list[int | None]:
    """``chosen.subtasks[*].skill_index``: None where absent/null, else an int among ``known``.

    Anything else (a string, a float, a bool, a skill the skills dir does not have) is an error
    naming the field, since the skill gate would otherwise silently gate on nothing, or on the
    wrong skill.
    """
    if not plan:
        return []
    out: list[int | None] = []
    for i, s in enumerate(plan["chosen"]["subtasks"]):
        v = s.get("skill_index")
        if v is None:
            out.append(None)
            continue
        field = f"{plan_path or 'PLAN.json'}: field 'chosen.subtasks[{i}].skill_index'"
        if isinstance(v, bool) or not isinstance(v, int):
            raise HsrError(f"{field} is {v!r}, not an integer skill index (or null)")
        if known is not None and v not in known:
            have = f"{min(known)}..{max(known)}" if known else "none"
            raise HsrError(f"{field} is {v}, not a skill of the skills dir (skills {have})")
        out.append(v)
    return out


def plan_skills_dir(skills: Path | None, plan: dict | None, plan_path: Path | None) -> Path | None:
    """The skills dir for the gate: ``--skills``, else PLAN.json's ``skills_dir`` (a relative one
    is relative to PLAN.json's directory, where ``plan`` writes it from)."""
    if skills is not None:
        if not Path(skills).is_dir():
            raise HsrError(f"--skills: {skills} is not a directory")
        return Path(skills)
    value = (plan or {}).get("skills_dir")
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise HsrError(f"{plan_path}: field 'skills_dir' is {value!r}, not a directory path")
    d = Path(value).expanduser()
    if not d.is_absolute() and plan_path is not None:
        d = Path(plan_path).resolve().parent / d
    if not d.is_dir():
        raise HsrError(
            f"{plan_path}: field 'skills_dir': {d} is not a directory (relative paths are taken "
            "from PLAN.json's directory); pass --skills DIR, or --no-skill-gate"
        )
    return d


def check_plan_skills(plan: dict | None, plan_path: Path | None, skills_dir: Path | None) -> None:
    """Refuse a skills dir whose skills changed since ``plan`` grounded its subtasks in it
    (``skills_definition``: re-clustered, other K): the old indices would gate each subtask onto
    another skill, silently. A plan from before the field is not checked."""
    from hsr_curate.skills.skillset import SKILLS_FILE, SkillSet

    recorded = (plan or {}).get("skills_definition")
    if recorded is None or skills_dir is None or not (Path(skills_dir) / SKILLS_FILE).is_file():
        return
    now = SkillSet.load(skills_dir).definition
    if now != recorded:
        raise DataError(
            f"{plan_path or 'PLAN.json'}: field 'skills_definition' is {recorded}, but the skills of "
            f"{Path(skills_dir) / SKILLS_FILE} are now {now} (re-clustered since the plan was made): "
            "run plan again on these skills, or pass --no-skill-gate"
        )


def load_episode_skills(
    skills_dir: str | Path | None, prior: Source, needed: Iterable[int] | None = None
) -> tuple[pd.DataFrame | None, set[int] | None]:
    """``episode_skills.parquet`` (episode_index, skill_index) of a skills dir made from ``prior``,
    and its skill indices; (None, None) without a skills dir. A skills dir from another prior
    (``skills.json`` ``source.fingerprint``, else the episode coverage) or without the table is an
    error, never a silent no-gate. Without a fingerprint, every episode in ``needed`` (default: all
    of the prior's; retrieval passes the candidate episodes with an instruction, since ``cluster``
    gives no skill to an episode without one) must have a skill."""
    if skills_dir is None:
        return None, None
    from hsr_curate.skills.skillset import EPISODE_SKILLS_FILE, SKILLS_FILE, SkillSet

    f = Path(skills_dir) / EPISODE_SKILLS_FILE
    if not f.is_file():
        raise DataError(
            f"{f}: not found, so the skill gate cannot run (pass --no-skill-gate to rank without it)"
        )
    from hsr_curate.data.source import parquet_errors

    with parquet_errors(f):
        df = pd.read_parquet(f)
    for col in ("episode_index", "skill_index"):
        if col not in df.columns:
            raise DataError(f"{f}: column '{col}' missing")
        if not pd.api.types.is_integer_dtype(df[col]):  # 5.5 would be truncated to skill 5
            raise DataError(f"{f}: field '{col}' must hold integers (dtype {df[col].dtype})")
    if df["episode_index"].duplicated().any():
        dup = int(df.loc[df["episode_index"].duplicated(), "episode_index"].iloc[0])
        raise DataError(f"{f}: field 'episode_index': episode {dup} has more than one skill row")
    have = {int(s) for s in df["skill_index"].unique()}
    out = df[["episode_index", "skill_index"]]
    if (Path(skills_dir) / SKILLS_FILE).is_file():
        ss = SkillSet.load(skills_dir)
        ss.check_source(prior, f)
        bad = sorted(have - set(range(ss.k)))
        if bad:
            raise DataError(
                f"{f}: field 'skill_index' has {bad[:5]}, not skills of {ss.root}/skills.json (k={ss.k})"
            )
        have = set(range(ss.k))
    else:
        warn(f"{Path(skills_dir) / SKILLS_FILE}: not found; checking {f} against the prior's episodes only")
    # the fingerprint says which prior; the rows must still cover it (an edited table would drop
    # episodes from the gate without a word)
    prior_eps = {int(e) for e in prior.episodes["episode_index"]}
    needed = prior_eps if needed is None else {int(e) for e in needed}
    rows = {int(e) for e in df["episode_index"]}
    missing, unknown = needed - rows, rows - prior_eps
    if missing or unknown:
        what = (
            f"misses {len(missing)} of the prior's episodes (e.g. {sorted(missing)[:5]})"
            if missing
            else f"has {len(unknown)} episode(s) the prior lacks (e.g. {sorted(unknown)[:5]})"
        )
        raise DataError(f"{f}: field 'episode_index' {what}: clustered from another prior, or edited?")
    return out, have
