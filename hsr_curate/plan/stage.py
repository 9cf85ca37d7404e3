"""The ``plan`` stage: a target instruction (+ a skills dir) in, PLAN.json out.

PLAN.json's ``warnings`` lists what :func:`hsr_curate.plan.check.check_plan` flags in the chosen
plan (empty when nothing is doubtful).

Modes follow the paper's decomposition ablation: ``llm`` (no skills in the prompt, no confidence),
``llm+skills`` (skills in the prompt, no confidence), ``hsr`` (skills in the prompt and
Score = S_sem · Π C), and a human plan read from a file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

from hsr_curate.cache import stable_hash
from hsr_curate.config import PlanConfig
from hsr_curate.console import warn
from hsr_curate.errors import ConfigError, DataError, HsrError
from hsr_curate.fsutil import check_writable, write_text_atomic
from hsr_curate.plan.backends import LLMPlanner, LocalChatClient, OpenAIChatClient, Planner
from hsr_curate.plan.check import check_plan
from hsr_curate.plan.parsing import RawPlan, parse_plans
from hsr_curate.plan.rules import RulesPlanner
from hsr_curate.plan.scoring import MODES, score_plans

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class PlanResult:
    """What ``plan`` wrote: PLAN.json's fields (``document()``) and where it went (``out``; None
    under ``--check`` alone). ``--json`` prints ``document()``: exactly PLAN.json, as before."""

    out: Path | None
    schema_version: int
    instruction: str
    chosen: dict
    candidates: list[dict]
    planner: str
    model: str | None
    prompt_hash: str
    mode: str
    unscored_skills: bool
    skills_dir: str | None
    skills_definition: str | None  # SkillSet.definition of skills_dir (None: not grounded)
    rejected: list[dict]
    warnings: list[str]

    def document(self) -> dict:
        """The PLAN.json document (every field but ``out``)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "out"}


def make_planner(cfg: PlanConfig, skillset=None) -> Planner:
    if cfg.planner == "rules":
        return RulesPlanner(skillset if cfg.mode != "llm" else None)
    if cfg.planner == "openai":
        client = OpenAIChatClient(
            cfg.base_url, cfg.model, cfg.api_key_env, cfg.timeout_s, cfg.retries, cfg.temperature, cfg.seed
        )
        return LLMPlanner(client, "openai")
    if cfg.planner == "local":
        return LLMPlanner(LocalChatClient(cfg.model, cfg.temperature, cfg.seed), "local")
    raise ConfigError(f"planner: unknown backend '{cfg.planner}'")


def read_human_plan(path: str | Path) -> list[str]:
    """A JSON or YAML list of subtask strings (or any shape :func:`parse_plans` accepts)."""
    from hsr_curate.config import load_yaml_file

    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: human plan file not found")
    obj = load_yaml_file(p, DataError, "human plan file")  # YAML is a superset of JSON
    plans, rejected = parse_plans(obj)
    if not plans:
        raise DataError(f"{p}: no subtasks found ({rejected[0]['reason'] if rejected else 'empty'})")
    return plans[0].subtasks


def plan_instruction(
    instruction: str,
    cfg: PlanConfig,
    skillset=None,
    planner: Planner | None = None,
    human_plan: list[str] | None = None,
) -> dict:
    """Build the PLAN.json document (does not write it)."""
    if not instruction or not instruction.strip():
        raise HsrError("plan: the instruction is empty")
    if cfg.mode not in MODES:
        raise ConfigError(f"mode: unknown '{cfg.mode}' (expected one of {', '.join(MODES)})")
    if cfg.mode != "llm" and skillset is None and human_plan is None:
        raise HsrError(f"mode '{cfg.mode}' needs --skills SKILLS_DIR (or use --mode llm)")
    use_conf = cfg.mode == "hsr"
    unscored = bool(skillset is not None and use_conf and not skillset.scored)
    if unscored:
        warn("skills dir has no confidences (run `hsr-curate score`): C(s) = 1 for every skill")
    if human_plan is not None:
        name, model, phash, rejected = "human", None, stable_hash(human_plan), []
        raw = [RawPlan(list(human_plan), 1.0, 0)]
    else:
        planner = planner or make_planner(cfg, skillset)
        skills_in_prompt = skillset.skills if (skillset is not None and cfg.mode != "llm") else None
        prop = planner.propose(instruction.strip(), cfg.candidates, skills_in_prompt)
        name, model, phash, rejected, raw = (
            planner.name,
            planner.model,
            prop.prompt_hash,
            prop.rejected,
            prop.plans,
        )
        if any("fallback" in p.repairs for p in raw):
            warn(f"planner '{name}' returned no usable plan; using the instruction undecomposed")
    # mode llm is the planner alone (the paper's "LLM only"): its plans are not grounded in skills,
    # so retrieval does not gate subtasks by skill either
    grounding = skillset if cfg.mode != "llm" or human_plan is not None else None
    candidates = score_plans(raw, grounding, use_confidence=use_conf)
    names = grounding.names if grounding is not None else None
    warnings = check_plan(candidates[0]["subtasks"], cfg.min_skill_similarity, names)
    for w in warnings:
        warn(w)
    return {
        "schema_version": SCHEMA_VERSION,
        "instruction": instruction.strip(),
        "chosen": candidates[0],
        "candidates": candidates,
        "planner": name,
        "model": model,
        "prompt_hash": phash,
        "mode": "human" if human_plan is not None else cfg.mode,
        "unscored_skills": unscored,
        # absolute: retrieve reads it from wherever PLAN.json is used (a relative one is taken
        # relative to PLAN.json's directory there)
        "skills_dir": str(grounding.root.resolve()) if grounding is not None and grounding.root else None,
        # what the subtasks' skill indices mean: retrieve refuses a skills dir re-clustered since
        "skills_definition": grounding.definition if grounding is not None else None,
        "rejected": rejected,
        "warnings": warnings,
    }


def run_plan(
    instruction: str,
    cfg: PlanConfig,
    skills: str | Path | None = None,
    human_plan: str | Path | None = None,
    out: str | Path | None = None,
    overwrite: bool = False,
) -> PlanResult:
    """The whole stage: plan ``instruction`` over the skills dir (or a human plan file) and write
    PLAN.json to ``out`` when given (checked writable before any planning)."""
    from hsr_curate.skills.skillset import SkillSet

    out = Path(out) if out is not None else None
    if out is not None:
        check_writable(out, overwrite, inputs=[skills])
    ss = SkillSet.load(skills) if skills is not None else None
    human = read_human_plan(human_plan) if human_plan is not None else None
    doc = plan_instruction(instruction, cfg, ss, human_plan=human)
    if out is not None:
        write_plan(doc, out, overwrite=overwrite)
    return PlanResult(out=out, **doc)


def write_plan(doc: dict, out: str | Path, overwrite: bool = False) -> Path:
    out = Path(out)
    check_writable(out, overwrite, inputs=[doc.get("skills_dir")])
    write_text_atomic(out, json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
    return out
