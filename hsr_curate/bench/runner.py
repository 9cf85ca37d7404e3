"""``run_bench``: generate → cluster → score → plan → retrieve → train → eval, for every method.

Each stage's output lives under BENCH_DIR with a ``.key`` file holding the content hash of its
inputs and config; a re-run skips every stage whose key still matches, so adding a method, a seed
or a target only computes what is new. Results are rows of ``results.csv`` (one per method × task ×
seed), each produced by rollouts of a policy this run trained.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from hsr_curate import __version__
from hsr_curate.cache import stable_hash
from hsr_curate.config import BenchConfig, ClusterConfig, PlanConfig, RetrieveConfig, ScoreConfig, TrainConfig
from hsr_curate.console import info
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import write_text_atomic


@dataclass(frozen=True)
class Variant:
    """One row of the table: how to retrieve (if at all), how to plan, how to train."""

    name: str
    method: str | None  # retrieval method; None = no retrieval (BC)
    train_mode: str
    plan_mode: str = "hsr"
    retrieve: dict = field(default_factory=dict)  # RetrieveConfig overrides
    human_plan: bool = False


def variants(cfg: BenchConfig) -> list[Variant]:
    """The methods of Table I (baselines co-train, HSR two-stage) plus the ablations if asked."""
    out = []
    for m in cfg.methods:
        if m == "bc":
            out.append(Variant("bc", None, "bc"))
        elif m == "hsr":
            out.append(Variant("hsr", "hsr", "two-stage"))
        else:
            out.append(Variant(m, m, "cotrain"))
    if cfg.ablations:
        out += [
            Variant("hsr-no-decompose", "hsr", "two-stage", retrieve={"decompose": False}),
            Variant("hsr-no-rerank", "hsr", "two-stage", retrieve={"rerank": False}),
            Variant("hsr-cotrain", "hsr", "cotrain"),
            Variant("br-two-stage", "br", "two-stage"),
            Variant("hsr-plan-human", "hsr", "two-stage", human_plan=True),
        ]
        if cfg.planner != "rules":  # the rules planner reads no prompt: llm / llm+skills would equal hsr
            out += [
                Variant("hsr-plan-llm", "hsr", "two-stage", plan_mode="llm"),
                Variant("hsr-plan-llm+skills", "hsr", "two-stage", plan_mode="llm+skills"),
            ]
    return out


class _Stage:
    """A cached step: ``run(dir)`` is called only when ``dir/.key`` differs from ``key``."""

    def __init__(self, path: Path, key: str):
        # the package version is part of every key: an upgrade recomputes instead of trusting old outputs
        self.path, self.key = path, stable_hash(key, __version__)

    @property
    def done(self) -> bool:
        kf = self.path.parent / f".{self.path.name}.key"
        return self.path.exists() and kf.is_file() and kf.read_text().strip() == self.key

    def run(self, fn: Callable[[Path], object]) -> bool:
        """Run ``fn(path)`` unless cached; returns True when it ran."""
        if self.done:
            return False
        if self.path.exists():
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fn(self.path)
        write_text_atomic(self.path.parent / f".{self.path.name}.key", self.key)
        return True


def _log(msg: str) -> None:
    info(f"[bold cyan]bench[/bold cyan] {msg}")


def run_bench(cfg: BenchConfig, out: str | Path) -> pd.DataFrame:
    """Run the experiment into ``out`` and return the results table (also written to disk)."""
    from hsr_curate.sim.tasks import get_suite

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "bench_config.json", cfg.model_dump_json(indent=2))
    t_start = time.perf_counter()
    specs = get_suite(cfg.suite)
    if cfg.tasks:
        known = {t.name: t for t in specs}
        missing = [t for t in cfg.tasks if t not in known]
        if missing:
            raise HsrError(f"bench: unknown task(s) {missing}; suite '{cfg.suite}' has {sorted(known)}")
        specs = [known[t] for t in cfg.tasks]
    if cfg.max_targets:
        specs = specs[: cfg.max_targets]
    timings: dict[str, float] = {}

    @contextmanager
    def timed(name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        yield
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0

    # ---- data --------------------------------------------------------------------------------
    from hsr_curate.sim.generate import generate

    data_key = {"seed": cfg.data_seed, "image_size": cfg.image_size}
    gen_kw = {"seed": cfg.data_seed, "image_size": cfg.image_size}
    if cfg.prior is not None:
        prior = Path(cfg.prior)
        prior_key = stable_hash(str(prior.resolve()))
    else:
        prior = out / "data" / "prior"
        prior_key = stable_hash("prior", cfg.prior_episodes_per_task, data_key)
        st = _Stage(prior, prior_key)
        if not st.done:
            _log(f"generating the prior ({cfg.prior_episodes_per_task} episodes per task)")
        with timed("generate"):
            st.run(lambda p: generate("prior", p, cfg.prior_episodes_per_task, **gen_kw, workers=cfg.workers))
    targets: dict[str, Path] = {}
    for spec in specs:
        tdir = out / "data" / "targets" / spec.name
        st = _Stage(tdir, stable_hash("target", spec.name, cfg.target_demos, data_key))
        with timed("generate"):
            st.run(
                lambda p, n=spec.name: generate(
                    cfg.suite, p, cfg.target_demos, **gen_kw, tasks=[n], progress=False
                )
            )
        targets[spec.name] = tdir

    # ---- skills: cluster + score ----------------------------------------------------------------
    from hsr_curate.skills.confidence import run_score
    from hsr_curate.skills.stage import run_cluster

    skills_dir = out / "skills"
    ccfg = ClusterConfig()
    scfg = ScoreConfig(steps=cfg.score_steps)
    skills_key = stable_hash(prior_key, ccfg.model_dump(mode="json"), scfg.model_dump(mode="json"))

    def _skills(p: Path) -> None:
        _log("clustering the prior's instructions into skills")
        run_cluster(prior, p, ccfg)
        _log(f"scoring skill confidence C(s) ({cfg.score_steps} finetune steps)")
        run_score(prior, p, scfg)

    with timed("cluster+score"):
        _Stage(skills_dir, skills_key).run(_skills)

    # ---- plans -----------------------------------------------------------------------------------
    from hsr_curate.plan.stage import plan_instruction, write_plan
    from hsr_curate.skills.skillset import SkillSet

    skillset = SkillSet.load(skills_dir)
    vs = variants(cfg)
    plan_files: dict[tuple[str, str], Path] = {}
    for v in vs:
        if v.method is None:
            continue
        for spec in specs:
            tag = "human" if v.human_plan else v.plan_mode
            if (tag, spec.name) in plan_files:
                continue
            pcfg = PlanConfig(planner=cfg.planner, mode=v.plan_mode)
            path = out / "plans" / tag / f"{spec.name}.json"

            def _plan(p: Path, spec=spec, pcfg=pcfg, human=v.human_plan) -> None:
                human_plan = [s.instruction for s in spec.subtasks] if human else None
                doc = plan_instruction(spec.instruction, pcfg, skillset=skillset, human_plan=human_plan)
                write_plan(doc, p)

            st = _Stage(path, stable_hash(skills_key, pcfg.model_dump(mode="json"), spec.instruction, tag))
            with timed("plan"):
                st.run(_plan)
            plan_files[(tag, spec.name)] = path

    # ---- retrieve, train, eval --------------------------------------------------------------------
    from hsr_curate.retrieve.pipeline import retrieve
    from hsr_curate.sim.eval import evaluate
    from hsr_curate.sim.policy import load_policy
    from hsr_curate.train.two_stage import train

    rows: list[dict] = []
    for v in vs:
        for spec in specs:
            rdir: Path | None = None
            retrieved_frames = 0
            rkey = "none"
            if v.method is not None:
                tag = "human" if v.human_plan else v.plan_mode
                plan_path = plan_files[(tag, spec.name)]
                rcfg = RetrieveConfig(method=v.method, seed=cfg.data_seed, **v.retrieve)
                rdir = out / "retrieved" / v.name / spec.name
                rkey = stable_hash(prior_key, skills_key, rcfg.model_dump(mode="json"), plan_path.read_text(),
                                   spec.name, cfg.target_demos)  # fmt: skip
                st = _Stage(rdir, rkey)
                if not st.done:
                    _log(f"retrieve  {v.name:<18} {spec.name}")
                with timed("retrieve"):
                    st.run(
                        lambda p, rcfg=rcfg, pp=plan_path, n=spec.name: retrieve(
                            prior, targets[n], p, cfg=rcfg, plan=pp
                        )
                    )
                summary = json.loads((rdir / "retrieval.json").read_text())
                retrieved_frames = int(summary["stages"][summary["final_stage"]]["frames"])
            for seed in cfg.seeds:
                tcfg = TrainConfig(
                    mode=v.train_mode, seed=seed, pretrain_steps=cfg.pretrain_steps,
                    finetune_steps=cfg.finetune_steps, batch_size=cfg.batch_size, image_size=cfg.image_size,
                    encoder=cfg.encoder,
                )  # fmt: skip
                run_dir = out / "runs" / v.name / spec.name / f"seed{seed}"
                st = _Stage(run_dir, stable_hash(rkey, tcfg.model_dump(mode="json"), spec.name))
                if not st.done:
                    _log(f"train     {v.name:<18} {spec.name} seed {seed} ({v.train_mode})")
                with timed("train"):
                    st.run(
                        lambda p, tcfg=tcfg, rdir=rdir, n=spec.name: train(
                            targets[n], rdir, tcfg, p, show_progress=False
                        )
                    )
                ev_file = run_dir / "eval.json"
                ev_key = stable_hash(st.key, cfg.episodes, seed, cfg.suite)
                ev = json.loads(ev_file.read_text()) if ev_file.is_file() else {}
                if ev.get("key") != ev_key:
                    _log(f"eval      {v.name:<18} {spec.name} seed {seed} ({cfg.episodes} episodes)")
                    with timed("eval"):
                        res = evaluate(
                            load_policy(run_dir), cfg.suite, tasks=[spec.name], episodes=cfg.episodes,
                            seeds=[seed], image_size=cfg.image_size,
                        )  # fmt: skip
                    r = res.results[0]
                    ev = {"key": ev_key, "success_rate": r.success_rate, "successes": r.successes,
                          "episodes": r.episodes, "mean_steps": r.mean_steps,
                          "progress": r.progress}  # fmt: skip
                    write_text_atomic(ev_file, json.dumps(ev, indent=2))
                rows.append({
                    "method": v.name, "task": spec.name, "seed": seed, "success_rate": ev["success_rate"],
                    "progress": ev.get("progress", 0.0),
                    "episodes": ev["episodes"], "retrieved_frames": retrieved_frames,
                    "train_steps": cfg.pretrain_steps + cfg.finetune_steps,
                })  # fmt: skip
                _log(f"result    {v.name:<18} {spec.name} seed {seed}: {100 * ev['success_rate']:.0f}%")
    df = pd.DataFrame(rows)
    write_results(df, out)
    timings["total"] = time.perf_counter() - t_start
    rounded = {k: round(v, 1) for k, v in timings.items()}
    write_text_atomic(out / "timings.json", json.dumps(rounded, indent=2))
    return df


def write_results(df: pd.DataFrame, out: Path) -> dict[str, Path]:
    from hsr_curate.bench.report import bar_chart, to_markdown

    paths = {"csv": out / "results.csv", "md": out / "results.md", "png": out / "results.png"}
    write_text_atomic(paths["csv"], df.to_csv(index=False))
    md = to_markdown(df)
    if "progress" in df:
        md += "\n" + to_markdown(df, "progress")
    write_text_atomic(paths["md"], md)
    bar_chart(df, paths["png"])
    return paths
