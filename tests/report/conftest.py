"""A real pipeline on the embedded benchmark for the report tests: cluster → score → plan → retrieve.

Built once per session on the shared ``sim_prior`` / ``sim_targets`` fixtures (32x32 PNG cameras),
with small settings (score 30 steps state-only, a 2-epoch VAE) so it takes seconds, not minutes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

TASK = "put the white mug in the microwave and close it"


@pytest.fixture(scope="session")
def pipeline(sim_prior: Path, sim_targets: Path, tmp_path_factory) -> dict:
    from hsr_curate.config import ClusterConfig, PlanConfig, RetrieveConfig, ScoreConfig
    from hsr_curate.plan.stage import plan_instruction, write_plan
    from hsr_curate.retrieve.pipeline import retrieve
    from hsr_curate.skills.confidence import run_score
    from hsr_curate.skills.skillset import SkillSet
    from hsr_curate.skills.stage import run_cluster

    root = tmp_path_factory.mktemp("report_pipeline")
    run_cluster(sim_prior, root / "clustered", ClusterConfig())
    skills = root / "skills"  # score writes the scored skills dir that plan and report read
    run_score(
        sim_prior,
        root / "clustered",
        ScoreConfig(steps=30, use_images=False),
        out=skills,
        show_progress=False,
    )
    plan = write_plan(plan_instruction(TASK, PlanConfig(), SkillSet.load(skills)), root / "PLAN.json")
    runs = {}
    for method in ("hsr", "language", "br"):
        cfg = RetrieveConfig(method=method, vae_epochs=2, vae_hidden=32)
        out = root / method
        retrieve(sim_prior, sim_targets, out, cfg=cfg, plan=plan, target_task=TASK)
        runs[method] = out
    return {
        "root": root,
        "skills": skills,
        "plan": plan,
        "runs": runs,
        "prior": sim_prior,
        "target": sim_targets,
    }
