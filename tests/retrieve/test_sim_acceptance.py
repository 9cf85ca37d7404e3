"""Acceptance on the embedded benchmark: HSR retrieves frames of the target's skills more precisely.

For every target task of the ``targets`` suite, with an **oracle plan** (the task's ground-truth
subtask instructions from ``meta/hsr_sim.json``, grounded in a skill set clustered from the prior:
the paper's human-plan + skill-set setting), the share of retrieved frames that come from prior
tasks sharing a skill with the target (ground truth: ``meta/hsr_sim.json``) is compared across HSR,
Language and Random. The headline numbers with the offline ``rules`` planner's plans (no oracle)
come from ``benchmarks/baseline_quality.py``, not from this test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from hsr_curate.config import ClusterConfig, RetrieveConfig
from hsr_curate.report.artifacts import find_runs
from hsr_curate.report.ground_truth import load_ground_truth, skill_coverage, skill_precision
from hsr_curate.retrieve.inputs import slug
from hsr_curate.retrieve.pipeline import retrieve


def _oracle_plans(sim_prior, sim_targets, tmp_path):
    from hsr_curate.skills.skillset import SkillSet
    from hsr_curate.skills.stage import run_cluster

    skills = tmp_path / "skills"
    run_cluster(sim_prior, skills, ClusterConfig())
    ss = SkillSet.load(skills)
    plans = tmp_path / "plans"
    for spec in json.loads((sim_targets / "meta" / "hsr_sim.json").read_text())["tasks"]:  # ORACLE plan
        texts = [s["instruction"] for s in spec["subtasks"]]
        idx, _ = ss.assign(texts)
        d = plans / slug(spec["instruction"])
        d.mkdir(parents=True)
        subtasks = [{"instruction": t, "skill_index": int(i)} for t, i in zip(texts, idx, strict=True)]
        plan = {
            "instruction": spec["instruction"],
            "skills_dir": str(skills),
            "chosen": {"subtasks": subtasks},
        }
        (d / "PLAN.json").write_text(json.dumps(plan))
    return plans


def test_hsr_skill_precision_beats_language_and_random(sim_prior, sim_targets, tmp_path, capsys):
    plans = _oracle_plans(sim_prior, sim_targets, tmp_path)
    prior_sk = load_ground_truth([sim_prior])  # ground truth: meta/hsr_sim.json
    target_sk = load_ground_truth([sim_targets])
    prec: dict[str, dict[str, float]] = {}
    cov: dict[str, dict[str, float]] = {}
    for method in ("hsr", "language", "random"):
        out = tmp_path / method
        retrieve(
            sim_prior,
            sim_targets,
            out,
            cfg=RetrieveConfig(method=method, no_copy=True),
            plan=plans,
            all_tasks=True,
        )
        for run in find_runs([out]):
            rows, task = run.rows(), run.target_task
            prec.setdefault(task, {})[method] = skill_precision(rows, target_sk[task], prior_sk)
            cov.setdefault(task, {})[method] = skill_coverage(rows, target_sk[task], prior_sk)
    with capsys.disabled():
        print("\nskill precision / coverage per target (hsr, language, random):")
        for task, p in prec.items():
            c = cov[task]
            print(
                f"  {p['hsr']:.3f} {p['language']:.3f} {p['random']:.3f} | "
                f"{c['hsr']:.2f} {c['language']:.2f} {c['random']:.2f}  {task}"
            )
    assert len(prec) == 10
    for task, p in prec.items():
        assert p["hsr"] > p["random"], task
        # Language ties HSR at 1.0 where the whole instruction reads like a pick-and-place prior task
        assert p["hsr"] >= p["language"], task
        assert cov[task]["hsr"] >= cov[task]["language"], task
    mean = {m: float(np.mean([p[m] for p in prec.values()])) for m in ("hsr", "language", "random")}
    assert mean["hsr"] > mean["language"] > mean["random"]
    assert sum(p["hsr"] > p["language"] for p in prec.values()) >= 3


def _precision_per_target(out, sim_prior, sim_targets) -> dict[str, float]:
    prior_sk, target_sk = load_ground_truth([sim_prior]), load_ground_truth([sim_targets])
    out_prec = {}
    for run in find_runs([out]):
        rows, task = run.rows(), run.target_task
        out_prec[task] = skill_precision(rows, target_sk[task], prior_sk)
    return out_prec


def test_flow_retrieval_on_the_embedded_benchmark(sim_prior, sim_targets, tmp_path, capsys):
    """Flow Retrieval runs on every target of the embedded benchmark with its paper budget (10% of
    the prior's frames) and names its features. Its skill precision is printed next to All's (the
    chance level) but not asserted: on these 32-64 px renders it stays at chance (docs/BASELINES.md
    explains why); tests/retrieve/test_vision.py checks that it retrieves by motion where motion
    tells tasks apart."""
    prec = {}
    for method in ("flow", "all"):
        out = tmp_path / method
        res = retrieve(
            sim_prior, sim_targets, out, cfg=RetrieveConfig(method=method, no_copy=True), all_tasks=True
        )
        prec[method] = _precision_per_target(out, sim_prior, sim_targets)
        if method == "flow":
            n = round(0.1 * res.tasks[0]["prior"]["frames"])
            assert all(t["stages"]["flow"]["frames"] == n for t in res.tasks)
            assert all("optical flow" in t["method_stats"]["features"] for t in res.tasks)
    assert len(prec["flow"]) == 10
    with capsys.disabled():
        mean = {m: float(np.mean(list(p.values()))) for m, p in prec.items()}
        truth = "ground truth: meta/hsr_sim.json"
        print(f"\nskill precision ({truth}): flow {mean['flow']:.3f}, all {mean['all']:.3f}")


@pytest.mark.slow  # four more retrievals on the sim prior
@pytest.mark.parametrize("method", ["br", "iwr", "strap", "flow"])
def test_frame_baselines_on_sim_match_hsr_budgets(sim_prior, sim_targets, tmp_path, method):
    task = "turn on the stove and put the pot on it"
    hsr = retrieve(
        sim_prior,
        sim_targets,
        tmp_path / "hsr",
        cfg=RetrieveConfig(decompose=False, no_copy=True),
        target_task=task,
    ).tasks[0]
    for budget, want in (
        ("rerank", hsr["stages"]["rerank"]["frames"]),
        ("matched", hsr["stages"]["lang"]["frames"] + hsr["stages"]["rerank"]["frames"]),
    ):
        cfg = RetrieveConfig(method=method, no_copy=True, budget=budget, decompose=False)
        summ = retrieve(sim_prior, sim_targets, tmp_path / f"{method}_{budget}", cfg=cfg, target_task=task)
        assert summ.tasks[0]["stages"][method]["frames"] == want
