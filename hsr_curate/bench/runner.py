"""``run_bench``: generate → cluster+score → plan → retrieve → (train → eval) per cell → report.

Each step's output lives under BENCH_DIR with a ``.NAME.key`` file holding the content hash of its
inputs and config (:class:`~hsr_curate.bench.cells.CachedStep`; :mod:`hsr_curate.bench.keys` says what
each step depends on, and a step's key includes the keys of the steps it reads); a re-run skips
every step whose key still matches, so an interrupted run resumes, adding a method, a seed or a
target computes only what is new, and a changed setting recomputes only the steps downstream of it
(``Bench.ran`` lists the steps that ran). Cells (one trained policy per variant × task × seed,
then its rollouts) run on ``jobs`` worker processes. Every number in ``results.csv`` comes from
rollouts of a policy this run trained.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import pandas as pd

from hsr_curate import __version__
from hsr_curate.bench.cells import CachedStep, Cell, copy_twin, init_worker, run_cell
from hsr_curate.bench.keys import (
    base_key,
    checkpoint_key,
    generation,
    given_prior_key,
    oracle_key,
    plan_key,
    prior_key,
    retrieve_key,
    skills_key,
    target_key,
    train_config_key,
    train_key,
    with_base,
)
from hsr_curate.bench.oracle import write_oracle
from hsr_curate.bench.variants import ORACLE, Variant, variants
from hsr_curate.cache import stable_hash
from hsr_curate.config import BenchConfig, ClusterConfig, PlanConfig, RetrieveConfig, ScoreConfig, TrainConfig
from hsr_curate.console import duration, info
from hsr_curate.data.manifest import subset_dir
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import keep_resumable, write_text_atomic
from hsr_curate.sim.tasks import TaskSpec
from hsr_curate.train.two_stage import training_data_key


def _log(msg: str) -> None:
    info(f"[bold cyan]bench[/bold cyan] {msg}")


@dataclass
class Timings:
    """Seconds per step kind; cells' train/eval are summed over workers (CPU-seconds of those steps).

    ``ran`` / ``cached`` count the steps of each kind this run computed / found in the cache, so a
    near-zero time reads as "cached", not as "fast". ``parts`` splits a kind whose steps differ in
    size (``generate:prior`` against ``generate:targets``): seconds and steps computed of each, so
    an estimate paces a part by its own steps.
    """

    steps: dict[str, float] = field(default_factory=dict)
    ran: dict[str, int] = field(default_factory=dict)
    cached: dict[str, int] = field(default_factory=dict)
    parts: dict[str, dict[str, float]] = field(default_factory=dict)

    @contextmanager
    def timed(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t0)

    def add(self, name: str, seconds: float) -> None:
        self.steps[name] = self.steps.get(name, 0.0) + seconds

    def count(self, kind: str, ran: bool, part: str | None = None, seconds: float = 0.0) -> None:
        """One step of ``kind`` computed (``ran``) or cached; a computed one of a ``part`` adds its
        ``seconds`` to that part."""
        counts = self.ran if ran else self.cached
        counts[kind] = counts.get(kind, 0) + 1
        if ran and part is not None:
            rec = self.parts.setdefault(f"{kind}:{part}", {"seconds": 0.0, "ran": 0})
            rec["seconds"] += seconds
            rec["ran"] += 1

    def ordered(self) -> dict[str, float]:
        """Seconds of every kind that ran or was cached, in :data:`STEPS` order, then the wall times."""
        kinds = [k for k in STEPS if k in self.steps or k in self.ran or k in self.cached]
        return {**{k: self.steps.get(k, 0.0) for k in kinds}, **self.steps}

    def record(self) -> dict:
        """This run's line of ``timings-history.jsonl``."""
        from datetime import UTC, datetime

        return {
            "finished": datetime.now(UTC).isoformat(timespec="seconds"),
            "version": __version__,
            "seconds": {k: round(s, 1) for k, s in self.ordered().items()},
            "ran": dict(self.ran),
            "cached": dict(self.cached),
            "parts": {
                k: {"seconds": round(v["seconds"], 1), "ran": int(v["ran"])} for k, v in self.parts.items()
            },
        }


@dataclass
class Retrieval:
    """One retrieval output of the bench and the facts results.csv reports about it."""

    path: Path
    key: str
    retrieved_frames: int  # frames in the set co-trained / finetuned with the target
    pretrain_frames: int  # frames of the pretraining set (two-stage: D_lang), else 0
    data_key: str | None  # what training reads from it (train.two_stage.training_data_key)


def _set_threads(n: int) -> None:
    """Fix the main process's thread counts (torch, faiss): results depend on them in the low bits."""
    import torch

    torch.set_num_threads(n)
    try:
        import faiss

        faiss.omp_set_num_threads(n)
    except ImportError:  # pragma: no cover - faiss is a dependency
        pass


#: the files a cached step's dir must still hold to count as done (what later steps read): one
#: deleted by hand makes the step run again instead of failing a later step with a missing file
REQUIRED: dict[str, tuple[str, ...]] = {
    "generate": ("meta/info.json",),
    "base": ("policy.json", "model.safetensors"),
    "cluster+score": ("skills.json", "episode_skills.parquet"),
    "retrieve": ("retrieval.json", "manifest.parquet"),
}

#: one line per bench run over a BENCH_DIR: its times and how many steps of each kind ran / were cached
HISTORY = "timings-history.jsonl"

#: the kinds of cached step, in the order a run goes through them (``cluster+score`` is one step:
#: both write the skills dir; ``copy`` gives a cell the result of its twin, :func:`copy_twin`)
STEPS = ("generate", "base", "cluster+score", "plan", "retrieve", "train", "eval", "copy", "report")


@dataclass(frozen=True)
class StepRun:
    """One cached step that ran (its key did not match): the kind and its output, relative to BENCH_DIR."""

    kind: str  # one of STEPS
    output: str


class Bench:
    """The steps of one bench run over ``out``, in order (:data:`STEPS`); each reads the artifacts
    of the ones before. ``ran`` lists the cached steps that ran, in order (a re-run with nothing
    changed leaves it empty)."""

    def __init__(self, cfg: BenchConfig, out: Path, dry_run: bool = False) -> None:
        from hsr_curate.sim.tasks import get_suite

        self.cfg, self.out = cfg, out
        # dry_run: every step says whether it is cached (``timings.cached``) or would run
        # (``timings.ran``, ``pending``) and nothing is computed or written (:meth:`preview`)
        self.dry_run = dry_run
        self.pending: list[StepRun] = []
        self.timings = Timings()
        self.ran: list[StepRun] = []
        specs = get_suite(cfg.suite)
        if cfg.tasks:
            known = {t.name: t for t in specs}
            missing = [t for t in cfg.tasks if t not in known]
            if missing:
                raise HsrError(f"bench: unknown task(s) {missing}; suite '{cfg.suite}' has {sorted(known)}")
            specs = [known[t] for t in cfg.tasks]
        if cfg.max_targets:
            specs = specs[: cfg.max_targets]
        self.specs: list[TaskSpec] = specs
        self.variants: list[Variant] = variants(cfg.methods, cfg.ablations)
        self.results: pd.DataFrame | None = None
        self.timings_record: dict | None = None  # set by run_steps: the line it adds to HISTORY
        # the policy every cell starts from and its key: a checkpoint given as --base-policy DIR
        # (checked here, before any step writes), or the one base() trains with --base-policy prior
        self.base_dir: Path | None = None
        self.base_key: str | None = None
        if isinstance(cfg.base_policy, Path):
            self.base_dir = check_base_checkpoint(cfg.base_policy, cfg.obs)
            self.base_key = checkpoint_key(cfg.base_policy)

    def _data_steps(self) -> None:
        """The steps before the cells, in order: every retrieval a cell reads, and what it needs."""
        self.generate()
        self.base()
        if any(v.method not in (None, ORACLE) for v in self.variants):
            self.cluster_score()
            self.plan()
        self.retrieve()

    def run(self) -> pd.DataFrame:
        """Every step in order; returns the results table."""
        self._data_steps()
        cells = self.cells()
        evals = self.run_cells([c for _, _, c in cells])
        return self.report(cells, evals)

    def preview(self) -> dict:
        """What :meth:`run` would compute and what it finds cached, computing and writing nothing.

        A retrieval whose plan is not made yet has no key yet, so its cells cannot be looked up:
        they count as ``unknown`` (at most that many more cells train; fewer where they turn out
        to be twins of other cells).
        """
        self._data_steps()
        known = [c for _, _, c in self.cells()]
        done, todo, twins, _ = self.partition(known)
        total = len(self.variants) * len(self.specs) * len(self.cfg.seeds)
        # a cell whose checkpoint is cached but not its evaluation (eval.json deleted, other rollouts)
        evaluate = sum(c.checkpoint.done for c in todo)
        cells = {"total": total, "cached": len(done), "train": len(todo) - evaluate, "evaluate": evaluate}
        cells |= {"copy": len(twins), "unknown": total - len(known)}
        # at most: unknown ones may turn out twins
        cells["to_run"] = cells["train"] + cells["evaluate"] + cells["unknown"]
        return {
            "steps": {"to_run": dict(self.timings.ran), "cached": dict(self.timings.cached)},
            "pending": [dataclasses.asdict(s) for s in self.pending],
            "cells": cells,
            "estimate": estimate(
                self.out / HISTORY,
                self.timings.ran,
                cells["to_run"],
                {p: int(v["ran"]) for p, v in self.timings.parts.items()},
            ),
        }

    def _step(
        self, kind: str, path: Path, key: str, build: Callable[[Path], object], note: str = "",
        part: str | None = None,
    ) -> bool:  # fmt: skip
        """Run ``build(path)`` unless its ``key`` is cached; time it under ``kind`` (timings.json
        keeps the keys it always had: the report is not timed) and log it in ``ran``; ``part``
        also times it under ``kind:part`` (:class:`Timings`). Returns whether ``path`` holds the
        step's output now (in a dry run: whether it is cached)."""
        st = CachedStep(path, key, REQUIRED.get(kind, ()))
        if self.dry_run:
            if not st.done:
                self.pending.append(StepRun(kind, str(path.relative_to(self.out))))
            self.timings.count(kind, not st.done, part)
            return st.done
        if note and not st.done:
            _log(note)
        t0 = time.perf_counter()
        with self.timings.timed(kind) if kind != "report" else contextlib.nullcontext():
            ran = st.run(build)
        if ran:
            self.ran.append(StepRun(kind, str(path.relative_to(self.out))))
        if kind != "report":
            self.timings.count(kind, ran, part, time.perf_counter() - t0)
        return True

    # ---- generate -------------------------------------------------------------------------------
    def generate(self) -> None:
        from hsr_curate.sim.generate import generate

        cfg, gen = self.cfg, generation(self.cfg)
        if cfg.prior is not None:
            self.prior = Path(cfg.prior)
            self.prior_key = given_prior_key(self.prior)
        elif all(v.method is None for v in self.variants) and cfg.base_policy != "prior":
            # BC alone reads no prior (nor does a base policy given as a checkpoint)
            self.prior, self.prior_key = self.out / "data" / "prior", "unused"
        else:
            self.prior, self.prior_key = self.out / "data" / "prior", prior_key(cfg)
            self._step(
                "generate", self.prior, self.prior_key,
                lambda p: generate("prior", p, cfg.prior_episodes_per_task, **gen, workers=cfg.workers),
                note=f"generating the prior ({cfg.prior_episodes_per_task} episodes per task)", part="prior",
            )  # fmt: skip
        self.targets: dict[str, Path] = {}
        for spec in self.specs:
            tdir = self.out / "data" / "targets" / f"{spec.name}-{cfg.target_demos}"
            self._step(
                "generate", tdir, target_key(cfg, spec),
                lambda p, n=spec.name: generate(
                    cfg.suite, p, cfg.target_demos, **gen, tasks=[n], progress=False
                ),
                part="targets",
            )  # fmt: skip
            self.targets[spec.name] = tdir

    # ---- base policy (--base-policy prior | DIR) -----------------------------------------------------
    def base(self) -> None:
        """The policy every cell starts from. ``prior``: train it on the whole prior under its own
        instructions, the way a VLA is pretrained on many tasks before it is adapted; it reads no
        target demos and no benchmark ground truth. A checkpoint dir: use that one, as it is. Every
        method (BC and the oracle too) finetunes the same base."""
        from hsr_curate.train.two_stage import train

        cfg = self.cfg
        if cfg.base_policy != "prior":  # none, or a checkpoint dir (set in __init__)
            return
        tcfg = TrainConfig(
            mode="bc", obs=cfg.obs, image_size=cfg.image_size, encoder=cfg.encoder, seed=cfg.data_seed,
            pretrain_steps=0, finetune_steps=cfg.base_steps, threads=cfg.threads,
            **({"batch_size": cfg.batch_size} if cfg.batch_size is not None else {}),
        )  # fmt: skip
        self.base_dir = self.out / "base"
        self.base_key = base_key(self.prior_key, tcfg)
        self._step(
            "base", self.base_dir, self.base_key,
            lambda p: train(self.prior, None, tcfg, p, overwrite=True, show_progress=True),
            note=f"training the base policy on the whole prior ({cfg.base_steps} steps)",
        )  # fmt: skip

    # ---- cluster + score (one step: both write the same skills dir) -------------------------------
    def cluster_score(self) -> None:
        from hsr_curate.skills.confidence import run_score
        from hsr_curate.skills.stage import run_cluster

        cfg = self.cfg
        ccfg = ClusterConfig()
        scfg = ScoreConfig(obs=cfg.obs, **({"steps": cfg.score_steps} if cfg.score_steps else {}))
        self.skills_dir = self.out / "skills"
        self.skills_key = skills_key(self.prior_key, ccfg, scfg)

        def build(p: Path) -> None:  # p: the scored skills dir; the clustering is its input, beside it
            _log("clustering the prior's instructions into skills")
            clustered = p.with_name(p.name + "-clustered")
            run_cluster(self.prior, clustered, ccfg, overwrite=True)
            _log(f"scoring skill confidence C(s) ({scfg.steps} steps, {scfg.obs} policy)")
            run_score(self.prior, clustered, scfg, out=p, show_progress=False)

        self._step("cluster+score", self.skills_dir, self.skills_key, build)

    # ---- plan -----------------------------------------------------------------------------------
    def plan(self) -> None:
        from hsr_curate.plan.stage import plan_instruction, write_plan
        from hsr_curate.skills.skillset import SkillSet

        skillsets: list[SkillSet] = []  # loaded by the first plan that is not cached

        def skillset() -> SkillSet:
            if not skillsets:
                skillsets.append(SkillSet.load(self.skills_dir))
            return skillsets[0]

        self.plan_files: dict[tuple[str, str], Path] = {}
        # a dry run's plans that are not cached (a plan file left by other settings is not the plan)
        self.plans_pending: set[Path] = set()
        for v in self.variants:
            if v.method in (None, ORACLE):
                continue
            for spec in self.specs:
                if (v.plan_tag, spec.name) in self.plan_files:
                    continue
                pcfg = PlanConfig(planner=self.cfg.planner, mode=v.plan_mode)
                path = self.out / "plans" / v.plan_tag / f"{spec.name}.json"
                # human: the task's ground-truth subtask list (an oracle input, labelled in results)
                human = [s.instruction for s in spec.subtasks] if v.human_plan else None

                def make(p: Path, spec=spec, pcfg=pcfg, human=human) -> None:
                    write_plan(
                        plan_instruction(spec.instruction, pcfg, skillset=skillset(), human_plan=human), p
                    )

                if not self._step("plan", path, plan_key(self.skills_key, pcfg, spec, v.plan_tag), make):
                    self.plans_pending.add(path)
                self.plan_files[(v.plan_tag, spec.name)] = path

    # ---- retrieve ---------------------------------------------------------------------------------
    def retrieve(self) -> None:
        from hsr_curate.retrieve.pipeline import retrieve

        cfg = self.cfg
        self.retrieved: dict[tuple[str, str], Retrieval] = {}
        for v in self.variants:
            if v.method is None:
                continue
            for spec in self.specs:
                rdir = self.out / "retrieved" / v.name / spec.name
                if v.method == ORACLE:
                    first = v.first_subtask_only
                    key = oracle_key(self.prior_key, spec, first)
                    present = self._step(
                        "retrieve", rdir, key,
                        lambda p, spec=spec, first=first: write_oracle(self.prior, spec, p, first),
                    )  # fmt: skip
                else:
                    plan_path = self.plan_files[(v.plan_tag, spec.name)]
                    if plan_path in self.plans_pending:  # a dry run: the plan, and so this key, comes later
                        self.pending.append(StepRun("retrieve", str(rdir.relative_to(self.out))))
                        self.timings.count("retrieve", True)
                        continue
                    rcfg = RetrieveConfig(method=v.method, seed=cfg.data_seed, no_copy=True, **v.retrieve)
                    key = retrieve_key(
                        self.prior_key, self.skills_key, rcfg, plan_path.read_text(), spec, cfg.target_demos
                    )
                    present = self._step(
                        "retrieve", rdir, key,
                        lambda p, rcfg=rcfg, pp=plan_path, n=spec.name: retrieve(
                            self.prior, self.targets[n], p, cfg=rcfg, plan=pp
                        ),
                        note=f"retrieve  {v.name:<20} {spec.name}",
                    )  # fmt: skip
                if present:
                    self.retrieved[(v.name, spec.name)] = _describe_retrieval(rdir, key, v.train_mode)

    # ---- cells: train + eval ------------------------------------------------------------------------
    def cells(self) -> list[tuple[Variant, TaskSpec, Cell]]:
        cfg = self.cfg
        given = ("pretrain_steps", "finetune_steps", "batch_size", "retrieved_task")
        overrides = {k: getattr(cfg, k) for k in given if getattr(cfg, k) is not None}
        pretrained = None if self.base_dir is None else str(self.base_dir.resolve())
        out = []
        for v in self.variants:
            for spec in self.specs:
                r = self.retrieved.get((v.name, spec.name))
                if v.method is not None and r is None:  # a dry run: its retrieval would run first
                    continue
                for seed in cfg.seeds:
                    tcfg = TrainConfig(
                        mode=v.train_mode, seed=seed, obs=cfg.obs, image_size=cfg.image_size,
                        encoder=cfg.encoder, threads=cfg.cell_threads, **{**overrides, **v.train},
                    )  # fmt: skip
                    run_dir = self.out / "runs" / v.name / spec.name / f"seed{seed}"
                    # keys hash the base policy's content key, not its path (a moved bench dir stays cached)
                    run_key = train_key(r.key if r else None, tcfg, spec, cfg.target_demos, self.base_key)
                    data = (r.data_key if r else "none") or run_key
                    twin = stable_hash(
                        data, train_config_key(tcfg), spec.name, cfg.target_demos, cfg.episodes,
                        cfg.suite, *with_base(self.base_key),
                    )  # fmt: skip
                    train_config = {**tcfg.model_dump(mode="json"), "pretrained": pretrained}
                    cell = Cell(
                        variant=v.name, task=spec.name, seed=seed, suite=cfg.suite,
                        target_dir=str(self.targets[spec.name]), retrieval_dir=str(r.path) if r else None,
                        run_dir=str(run_dir), train_config=train_config,
                        run_key=run_key, episodes=cfg.episodes, image_size=cfg.image_size,
                        num_envs=cfg.num_envs, threads=cfg.cell_threads, twin_key=twin,
                    )  # fmt: skip
                    out.append((v, spec, cell))
        return out

    @staticmethod
    def partition(cells: list[Cell]) -> tuple[dict[str, dict], list[Cell], list[Cell], dict[str, Cell]]:
        """(run_dir -> cached eval, cells to train, twins to copy, twin_key -> the cell copied from).

        Cells with the same inputs under two names (e.g. two plans that retrieve the same frames)
        train once; the others get a copy of the result (a finished cell is the preferred source).
        """
        done = {c.run_dir: ev for c in cells if (ev := c.cached_eval()) is not None}
        todo = [c for c in cells if c.run_dir not in done]
        source: dict[str, Cell] = {}
        for c in [*(c for c in cells if c.run_dir in done), *todo]:
            source.setdefault(c.twin_key, c)
        twins = [c for c in todo if source[c.twin_key] is not c]
        return done, [c for c in todo if source[c.twin_key] is c], twins, source

    def run_cells(self, cells: list[Cell]) -> dict[str, dict]:
        """Train and evaluate every cell not already cached, on ``jobs`` processes; run_dir -> eval."""
        done, todo, twins, source = self.partition(cells)
        for _ in done:
            self.timings.count("train", False)
            self.timings.count("eval", False)
        if todo:
            self._train_and_evaluate(todo, done)
        if twins:
            _log(f"{len(twins)} cell(s) train on the same data as another cell: copied, not retrained")
        for c in twins:
            src = source[c.twin_key]
            done[c.run_dir] = copy_twin(src, c, same_as=str(Path(src.run_dir).relative_to(self.out)))
            self.ran.append(StepRun("copy", str(Path(c.run_dir).relative_to(self.out))))
            self.timings.count("copy", True)
        return done

    def _train_and_evaluate(self, todo: list[Cell], done: dict[str, dict]) -> None:
        """Run ``todo`` on ``jobs`` processes, adding each evaluation to ``done``."""
        from hsr_curate.console import progress

        est = estimate(self.out / HISTORY, {}, len(todo))  # the pace of this dir's last run with cells
        pace = f", {duration(est['total'])} at this dir's last pace" if est else ""
        jobs = min(self.cfg.jobs, len(todo))
        _log(f"training and evaluating {len(todo)} cells on {jobs} process(es){pace}")
        t0 = time.perf_counter()
        with progress() as bar:
            task = bar.add_task("bench cells", total=len(todo), status="")

            def collect(res: dict) -> None:
                c = res["cell"]
                done[c["run_dir"]] = res["eval"]
                for k, s in res["seconds"].items():
                    self.timings.add(k, s)
                rel = str(Path(c["run_dir"]).relative_to(self.out))
                self.ran += [StepRun(kind, rel) for kind in res["ran"]]
                for kind in ("train", "eval"):
                    self.timings.count(kind, kind in res["ran"])
                bar.update(task, advance=1, status=f"{c['variant']} {c['task']} s{c['seed']}: "
                                                   f"{100 * res['eval']['success_rate']:.0f}%")  # fmt: skip

            if self.cfg.jobs <= 1:
                for c in todo:
                    collect(run_cell(c))
            else:
                ctx = get_context("spawn")
                with ProcessPoolExecutor(
                    self.cfg.jobs, mp_context=ctx, initializer=init_worker, initargs=(self.cfg.cell_threads,)
                ) as pool:
                    futures = [pool.submit(run_cell, c) for c in todo]
                    try:
                        for f in as_completed(futures):
                            collect(f.result())
                    except BaseException:
                        for f in futures:
                            f.cancel()
                        raise
        self.timings.add("cells (wall)", time.perf_counter() - t0)

    # ---- report -----------------------------------------------------------------------------------
    def report(self, cells: list[tuple[Variant, TaskSpec, Cell]], evals: dict[str, dict]) -> pd.DataFrame:
        """results.csv / results.md / results.png, rewritten only when the table changed."""
        df = results_table(self.cfg, cells, evals, self.retrieved)
        csv = df.to_csv(index=False)
        self._step(
            "report",
            self.out / "results.csv",
            stable_hash("report", csv),
            lambda _p: write_results(df, self.out),
        )
        self.results = df
        return df


def results_table(
    cfg: BenchConfig,
    cells: list[tuple[Variant, TaskSpec, Cell]],
    evals: dict[str, dict],
    retrieved: dict[tuple[str, str], Retrieval],
) -> pd.DataFrame:
    """One row per cell: the columns of ``results.csv``."""
    rows = []
    for v, spec, c in cells:
        ev = evals[c.run_dir]
        r = retrieved.get((v.name, spec.name))
        tc = TrainConfig(**c.train_config)
        rows.append(
            {
                "method": v.name,
                "task": spec.name,
                "seed": c.seed,
                "success_rate": ev["success_rate"],
                "progress": ev.get("progress", 0.0),
                "episodes": ev["episodes"],
                "retrieved_frames": r.retrieved_frames if r else 0,
                "pretrain_frames": r.pretrain_frames if r else 0,
                "train_steps": tc.pretrain_steps + tc.finetune_steps,
                "target_demos": cfg.target_demos,
                "oracle_input": v.oracle_input,
                "base_policy": str(cfg.base_policy),
                # equal in two rows: the same frames, config and rollouts (one trained, one copied)
                "training_data": c.twin_key,
            }
        )
    return pd.DataFrame(rows)


def _describe_retrieval(rdir: Path, key: str, train_mode: str) -> Retrieval:
    """``retrieved_frames``: frames of the final retrieval set (D_rerank, or the one set of a
    single-set method); ``pretrain_frames``: D_lang's frames (the set in ``d_lang/``, what
    ``train`` pretrains on) when the variant pretrains (two-stage)."""
    summary = json.loads((rdir / "retrieval.json").read_text())
    sets = summary["stages"]
    d_lang = [int(st["frames"]) for name, st in sets.items() if subset_dir(name) == "d_lang"]
    pretrain = d_lang[0] if train_mode == "two-stage" and d_lang else 0
    frames = int(sets[summary["final_stage"]]["frames"])
    return Retrieval(rdir, key, frames, pretrain, training_data_key(rdir))


def check_base_checkpoint(path: Path, obs: str) -> Path:
    """``path`` when it is a bundled checkpoint for the bench's observations, else one error line
    naming the file and field (before any cell starts, not in the first worker)."""
    from hsr_curate.errors import ConfigError
    from hsr_curate.train.policy import read_checkpoint_config

    cfg, _ = read_checkpoint_config(path)
    if cfg.obs != obs:
        raise ConfigError(
            f"{path / 'policy.json'}: field 'config.obs' is '{cfg.obs}', the bench's obs is '{obs}'"
        )
    return path


def _history_line(history: Path, number: int, line: str) -> dict | None:
    """One run's record from ``timings-history.jsonl`` (None for a blank line), or one error line."""
    from hsr_curate.errors import DataError

    if not line.strip():
        return None
    try:
        rec = json.loads(line)
    except ValueError:
        rec = None
    ok = isinstance(rec, dict) and all(isinstance(rec.get(k), dict) for k in ("seconds", "ran"))
    if not ok:
        raise DataError(f"{history}: line {number}: not a bench run's record (JSON with 'seconds' and 'ran')")
    return rec


def estimate(
    history: Path, to_run: dict[str, int], cells: int, parts: dict[str, int] | None = None
) -> dict | None:
    """Seconds the steps ``to_run`` and ``cells`` cells would take, at the pace of the newest
    run in ``history`` that computed each kind (cells: its wall seconds per evaluated cell, on
    that run's processes); None when no earlier run computed any of them.

    ``parts`` (e.g. ``{"generate:prior": 1, "generate:targets": 8}``) are paced by their own
    steps where a run recorded them: generating the prior takes minutes, a target's 5 demos
    seconds, so one pace per generate step would be wrong for either. A part no run recorded
    (a history from before parts) falls back to its kind's pace.
    """
    if not history.is_file():
        return None
    runs = [_history_line(history, i, line) for i, line in enumerate(history.read_text().splitlines(), 1)]
    runs = [r for r in runs if r is not None]

    def pace(stage: str, count: str) -> float | None:
        rec = next((r for r in reversed(runs) if r["ran"].get(count, 0) and stage in r["seconds"]), None)
        return None if rec is None else rec["seconds"][stage] / rec["ran"][count]

    def part_pace(name: str) -> float | None:
        rec = next((r for r in reversed(runs) if _part(r, name)["ran"]), None)
        return None if rec is None else _part(rec, name)["seconds"] / _part(rec, name)["ran"]

    seconds: dict[str, float] = {}
    for kind, n in {**to_run, "cells": cells}.items():
        if n <= 0 or kind in ("train", "eval", "copy"):  # cells are timed by their wall time
            continue
        stage, count = ("cells (wall)", "eval") if kind == "cells" else (kind, kind)
        mine = {p: m for p, m in (parts or {}).items() if p.split(":")[0] == kind and m}
        paced = [(m, part_pace(p)) for p, m in mine.items()]
        rest = n - sum(m for m, _ in paced)  # steps of no part, or of a part no run recorded
        rest += sum(m for m, p in paced if p is None)
        total = sum(m * p for m, p in paced if p is not None)
        if rest:
            kind_pace = pace(stage, count)
            if kind_pace is None:  # then no run computed a part of it either
                continue
            total += rest * kind_pace
        seconds[kind] = round(total, 1)
    if not seconds:
        return None
    return {"seconds": seconds, "total": round(sum(seconds.values()), 1)}


def _part(record: dict, name: str) -> dict:
    """A history record's seconds and steps computed of part ``name`` (zero when it has none)."""
    rec = record.get("parts")
    rec = rec.get(name) if isinstance(rec, dict) else None
    ok = isinstance(rec, dict) and isinstance(rec.get("ran"), int)
    ok = ok and isinstance(rec.get("seconds"), int | float)
    return rec if ok else {"seconds": 0.0, "ran": 0}


def preview_steps(cfg: BenchConfig, out: str | Path) -> dict:
    """``bench --dry-run``: :meth:`Bench.preview`; reads BENCH_DIR (which may not exist), writes nothing."""
    return Bench(cfg, Path(out), dry_run=True).preview()


def run_bench(cfg: BenchConfig, out: str | Path) -> pd.DataFrame:
    """Run the experiment into ``out`` and return the results table (also written to disk)."""
    return run_steps(cfg, out).results


def run_steps(cfg: BenchConfig, out: str | Path) -> Bench:
    """:func:`run_bench`, returning the :class:`Bench` (its ``results``, ``ran``, ``timings``)."""
    out = Path(out)
    t_start = time.perf_counter()
    b = Bench(cfg, out)  # checks the tasks and the base policy before anything is written
    out.mkdir(parents=True, exist_ok=True)
    keep_resumable(out)  # a cache of steps by design: an interrupt keeps what is done, and says so
    write_text_atomic(out / "bench_config.json", cfg.model_dump_json(indent=2))
    _set_threads(cfg.threads)
    b.run()
    b.timings.add("total (wall)", time.perf_counter() - t_start)
    record = b.timings_record = b.timings.record()
    write_text_atomic(out / "timings.json", json.dumps(record["seconds"], indent=2))
    # timings.json is this run's; the history keeps every run's, so a re-run from the cache (near-zero
    # times) does not lose what the computing runs took
    history = out / HISTORY
    old = history.read_text() if history.is_file() else ""
    write_text_atomic(history, old + json.dumps(record) + "\n")
    return b


def write_results(df: pd.DataFrame, out: Path) -> dict[str, Path]:
    from hsr_curate.bench.report import bar_chart, results_markdown

    paths = {"csv": out / "results.csv", "md": out / "results.md", "png": out / "results.png"}
    write_text_atomic(paths["csv"], df.to_csv(index=False))
    write_text_atomic(paths["md"], results_markdown(df))
    bar_chart(df, paths["png"])
    return paths
