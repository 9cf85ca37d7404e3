"""One cell of the table: train one policy (variant × task × seed) and evaluate it.

Cells are independent, so the bench runs them on a process pool (``--jobs``). A cell fixes its
torch thread count (``threads``), which is what makes its result the same whether it ran beside
other cells, alone, or in a fresh process (``bench ... --methods M --tasks T --seeds S``): the
thread count decides how BLAS splits sums, and so the low bits of every action.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from hsr_curate import __version__
from hsr_curate.cache import stable_hash
from hsr_curate.fsutil import write_text_atomic


class CachedStep:
    """A cached bench step: ``run(fn)`` calls ``fn(path)`` only when ``.NAME.key`` beside ``path``
    differs from ``key`` (the content hash of the step's inputs and config), or when one of the
    ``required`` files inside ``path`` is gone (a damaged output is recomputed, not trusted)."""

    def __init__(self, path: Path, key: str, required: tuple[str, ...] = ()):
        # the package version is part of every key: an upgrade recomputes instead of trusting old outputs
        self.path, self.key = Path(path), stable_hash(key, __version__)
        self.required = required

    @property
    def key_file(self) -> Path:
        return self.path.parent / f".{self.path.name}.key"

    @property
    def done(self) -> bool:
        return (
            self.path.exists()
            and self.key_file.is_file()
            and self.key_file.read_text().strip() == self.key
            and all((self.path / f).is_file() for f in self.required)
        )

    def run(self, fn: Callable[[Path], object]) -> bool:
        """Run ``fn(path)`` unless cached; returns True when it ran."""
        if self.done:
            return False
        if self.path.exists():
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fn(self.path)
        write_text_atomic(self.key_file, self.key)
        return True


@dataclass(frozen=True)
class Cell:
    """Everything a worker needs to train and evaluate one (variant, task, seed): plain data."""

    variant: str
    task: str
    seed: int
    suite: str
    target_dir: str
    retrieval_dir: str | None
    run_dir: str
    train_config: dict  # TrainConfig fields
    run_key: str
    episodes: int
    image_size: int
    num_envs: int
    threads: int
    #: equal for cells with the same training data, config, task, seed and rollouts (whatever
    #: variant names them): such cells give the same bytes, so the bench trains one and copies it
    twin_key: str

    @property
    def checkpoint(self) -> CachedStep:
        """The cell's training step (its run dir under ``run_key``)."""
        return CachedStep(Path(self.run_dir), self.run_key)

    @property
    def eval_key(self) -> str:
        # num_envs is not part of it: outcomes do not depend on it (tests/sim/test_batched_eval.py)
        return stable_hash(self.checkpoint.key, self.episodes, self.seed, self.suite)

    def cached_eval(self) -> dict | None:
        """The stored evaluation when both the checkpoint and the evaluation are current."""
        f = Path(self.run_dir) / "eval.json"
        if not (self.checkpoint.done and f.is_file()):
            return None
        ev = json.loads(f.read_text())
        return ev if ev.get("key") == self.eval_key else None


def run_cell(cell: Cell) -> dict:
    """Train (cached) and evaluate (cached) one cell; returns its ``eval.json``, timings and which
    of its steps ran (``train``, ``eval``)."""
    from hsr_curate.config import TrainConfig
    from hsr_curate.sim.eval import evaluate
    from hsr_curate.sim.policy import load_policy
    from hsr_curate.train.two_stage import torch_threads, train

    run_dir = Path(cell.run_dir)
    timing, ran = {"train": 0.0, "eval": 0.0}, []
    with torch_threads(cell.threads):
        t0 = time.perf_counter()
        tcfg = TrainConfig(**cell.train_config)
        # the bench owns run_dir: an unfinished run with the same config resumes, one left by another
        # config (a killed run before a change) is discarded instead of stopping the whole bench
        if cell.checkpoint.run(
            lambda p: train(cell.target_dir, cell.retrieval_dir, tcfg, p, overwrite=True, show_progress=False)
        ):
            ran.append("train")
        timing["train"] = time.perf_counter() - t0
        ev = cell.cached_eval()
        if ev is None:
            t1 = time.perf_counter()
            res = evaluate(
                load_policy(run_dir), cell.suite, tasks=[cell.task], episodes=cell.episodes,
                seeds=[cell.seed], image_size=cell.image_size, num_envs=cell.num_envs,
            )  # fmt: skip
            r = res.results[0]
            ev = {"key": cell.eval_key, "success_rate": r.success_rate, "successes": r.successes,
                  "episodes": r.episodes, "mean_steps": r.mean_steps, "progress": r.progress,
                  "outcomes": r.outcomes}  # fmt: skip
            write_text_atomic(run_dir / "eval.json", json.dumps(ev, indent=1))
            timing["eval"] = time.perf_counter() - t1
            ran.append("eval")
    return {"cell": asdict(cell), "eval": ev, "seconds": timing, "ran": ran}


def copy_twin(source: Cell, twin: Cell, same_as: str) -> dict:
    """Give ``twin`` the checkpoint and evaluation of ``source``, a finished cell with the same
    :attr:`Cell.twin_key`; returns the twin's ``eval.json``, which names the source (``same_as``).

    Exact, not an approximation: a cell's result depends only on what its twin key hashes (a cell
    trained in a fresh process reproduces its committed result, ``tests/bench/test_bench_cell.py``),
    so training the twin would write these same numbers.
    """
    from hsr_curate.fsutil import atomic_dir
    from hsr_curate.train.two_stage import work_dir_for

    src, dst = Path(source.run_dir), Path(twin.run_dir)
    step = CachedStep(dst, twin.run_key)
    # an unfinished training of the twin (a run killed before it had a twin) will never resume now
    for old in (dst, work_dir_for(dst)):
        if old.exists():
            shutil.rmtree(old)
    dst.parent.mkdir(parents=True, exist_ok=True)
    ev = {**json.loads((src / "eval.json").read_text()), "key": twin.eval_key, "same_as": same_as}
    # the copied run.json describes this cell's run dir, and says where its training happened
    run = {**json.loads((src / "run.json").read_text()), "out": str(dst), "same_as": same_as}
    with atomic_dir(dst) as tmp:
        shutil.copytree(src, tmp, dirs_exist_ok=True)
        (tmp / "eval.json").write_text(json.dumps(ev, indent=1))
        (tmp / "run.json").write_text(json.dumps(run, indent=2, default=str))
    write_text_atomic(step.key_file, step.key)
    return ev


def init_worker(threads: int) -> None:
    """Pool initializer: the environment the parent runs with, and ``threads`` torch threads."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    torch.set_num_threads(threads)
