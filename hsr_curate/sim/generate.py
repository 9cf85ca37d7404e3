"""Demonstration datasets: roll out the scripted experts and write LeRobot v3 (``libero`` layout).

Episodes are rolled out in worker processes (``workers``) and written in the parent in a fixed
order, so the output does not depend on the worker count. A failed expert episode is never
recorded: it is retried with a fresh seed. Every episode's seed derives from (``seed``, task,
episode, attempt) in the "demo" namespace; evaluation uses another namespace, so evaluation
layouts are never training layouts.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from hsr_curate.config import GenerateConfig, config_default
from hsr_curate.data.recording import abandon_recording
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import atomic_dir
from hsr_curate.sim.env import IMAGE_KEYS, STATE_KEY, TabletopEnv
from hsr_curate.sim.experts import ScriptedExpert
from hsr_curate.sim.layout import ENV_STATE_KEY, layout
from hsr_curate.sim.tasks import TaskSpec, select_tasks
from hsr_curate.sim.world import check_image_size

FPS = 20
STEPS_PER_SUBTASK = 120
NAMESPACES = {"demo": 0, "eval": 1, "show": 2}
#: ``--cameras`` choice -> the camera features written (``none``: an image-free, low-dim dataset)
CAMERA_SETS: dict[str, tuple[str, ...]] = {"none": (), "image": IMAGE_KEYS[:1], "both": IMAGE_KEYS}
DEFAULT_CAMERAS: str = config_default(GenerateConfig, "cameras")


def camera_keys(cameras: str) -> tuple[str, ...]:
    if cameras not in CAMERA_SETS:
        raise HsrError(f"--cameras: unknown '{cameras}' (choose from {', '.join(CAMERA_SETS)})")
    return CAMERA_SETS[cameras]


def episode_seed(namespace: str, seed: int, task_index: int, episode: int, attempt: int = 0) -> int:
    """A 32-bit reset seed, distinct per namespace / run seed / task / episode / retry."""
    ss = np.random.SeedSequence([NAMESPACES[namespace], seed, task_index, episode, attempt])
    return int(ss.generate_state(1)[0])


def features(image_size: int, video: bool, cameras: str = DEFAULT_CAMERAS) -> dict[str, dict]:
    """The dataset features (docs/ARCHITECTURE.md, "Embedded benchmark")."""
    img = {"dtype": "video" if video else "image", "shape": (image_size, image_size, 3)}
    img["names"] = ["height", "width", "channel"]
    env_names = list(layout().names)
    return {
        STATE_KEY: {"dtype": "float32", "shape": (8,), "names": None},
        ENV_STATE_KEY: {"dtype": "float32", "shape": (len(env_names),), "names": env_names},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
        **{key: dict(img) for key in camera_keys(cameras)},
        "subtask_index": {"dtype": "int64", "shape": (1,), "names": None},
    }


@dataclass
class Episode:
    """One recorded expert rollout (frame t: observation before action t)."""

    task: TaskSpec
    seed: int
    attempts: int
    states: np.ndarray
    env_states: np.ndarray
    actions: np.ndarray
    images: dict[str, np.ndarray]
    subtask: np.ndarray

    @property
    def length(self) -> int:
        return len(self.actions)

    def boundaries(self) -> list[list[int]]:
        """Per subtask, [from_frame, to_frame) within the episode."""
        out = []
        for i in range(len(self.task.subtasks)):
            idx = np.flatnonzero(self.subtask == i)
            out.append([int(idx[0]), int(idx[-1]) + 1] if len(idx) else [0, 0])
        return out


def rollout(env: TabletopEnv, task: TaskSpec, seed: int, max_steps: int | None = None) -> Episode | None:
    """Run the expert once; the episode if it succeeded, else ``None``."""
    max_steps = max_steps or STEPS_PER_SUBTASK * len(task.subtasks)
    obs = env.reset(task, seed)
    expert = ScriptedExpert(env, task, seed)
    states, env_states, actions, sub = [], [], [], []
    imgs: dict[str, list] = {k: [] for k in env.cameras}
    for _ in range(max_steps):
        action = expert.act()
        states.append(obs[STATE_KEY])
        env_states.append(obs[ENV_STATE_KEY])
        for k in env.cameras:
            imgs[k].append(obs[k])
        actions.append(action)
        sub.append(min(expert.subtask_index, len(task.subtasks) - 1))
        obs, success = env.step(action)
        if success:
            return Episode(
                task,
                seed,
                1,
                np.stack(states),
                np.stack(env_states),
                np.stack(actions),
                {k: np.stack(v) for k, v in imgs.items()},
                np.asarray(sub, dtype=np.int64),
            )
    return None


@dataclass
class _Job:
    task: TaskSpec
    task_index: int
    episode: int
    seed: int
    image_size: int
    max_attempts: int
    cameras: tuple[str, ...] = IMAGE_KEYS


def _run_job(job: _Job) -> Episode:
    env = _env_for(job.task.scene, job.image_size, job.cameras)
    for attempt in range(job.max_attempts):
        s = episode_seed("demo", job.seed, job.task_index, job.episode, attempt)
        ep = rollout(env, job.task, s)
        if ep is not None:
            ep.attempts = attempt + 1
            return ep
    raise HsrError(f"task '{job.task.name}': the expert failed {job.max_attempts} times in a row")


_ENVS: dict[tuple[str, int, tuple[str, ...]], TabletopEnv] = {}


def _env_for(scene: str, image_size: int, cameras: tuple[str, ...]) -> TabletopEnv:
    """One env per (scene, size, cameras) per process, reused across episodes."""
    key = (scene, image_size, cameras)
    if key not in _ENVS:
        _ENVS[key] = TabletopEnv(scene, image_size=image_size, cameras=cameras)
    return _ENVS[key]


def close_envs() -> None:
    while _ENVS:
        _ENVS.popitem()[1].close()


def _init_worker() -> None:
    import atexit
    import os

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    atexit.register(close_envs)  # free GL contexts before the interpreter tears down


def _embed_batched(dataset):  # same output as lerobot's io_utils.embed_images, one Arrow batch at a time
    from datasets.table import embed_table_storage

    fmt = dataset.format
    return dataset.with_format("arrow").map(embed_table_storage, batched=True).with_format(**fmt)


@contextlib.contextmanager
def _quiet_fast_writer() -> Iterator[None]:
    """While writing: embed PNG bytes batched (lerobot maps row by row, ~4x slower on small
    images; the resulting table is identical) and hide the per-episode ``datasets`` map bars."""
    import datasets
    from lerobot.datasets import dataset_writer

    original = getattr(dataset_writer, "embed_images", None)
    bars = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()
    if original is not None:
        dataset_writer.embed_images = _embed_batched
    try:
        yield
    finally:
        if original is not None:
            dataset_writer.embed_images = original
        if bars:
            datasets.enable_progress_bars()


@dataclass
class GenerateResult:
    path: Path
    suite: str
    n_tasks: int
    n_episodes: int
    n_frames: int
    retries: int
    seconds: float
    frames_per_s: float = field(default=0.0)


def generate(
    suite: str,
    out: str | Path,
    episodes_per_task: int,
    seed: int = config_default(GenerateConfig, "seed"),
    image_size: int = config_default(GenerateConfig, "image_size"),
    video: bool = config_default(GenerateConfig, "video"),
    workers: int = config_default(GenerateConfig, "workers"),
    tasks: list[str] | None = None,
    overwrite: bool = False,
    repo_id: str | None = None,
    max_attempts: int = config_default(GenerateConfig, "max_attempts"),
    progress: bool = True,
    cameras: str = DEFAULT_CAMERAS,
) -> GenerateResult:
    """Write ``episodes_per_task`` expert demos of each task of ``suite`` to ``out`` (LeRobot v3).

    ``cameras``: ``both`` (default), ``image`` (the third-person camera only) or ``none`` (an
    image-free dataset: state, environment state and action; nothing is rendered, ~5x faster).
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from hsr_curate.console import progress as bar

    if episodes_per_task < 1:
        raise HsrError("--episodes-per-task: must be at least 1")
    check_image_size(image_size)
    if video and image_size < 64:
        raise HsrError("--image-size: video features need at least 64 (the AV1 encoder fails below)")
    cams = camera_keys(cameras)
    specs = select_tasks(suite, tasks)
    index = {t.name: i for i, t in enumerate(select_tasks(suite, None))}
    jobs = [
        _Job(t, index[t.name], e, seed, image_size, max_attempts, cams)
        for t in specs
        for e in range(episodes_per_task)
    ]
    out = Path(out)
    t0 = time.perf_counter()
    n_frames, retries, meta_eps = 0, 0, []
    with atomic_dir(out, overwrite=overwrite) as tmp, _quiet_fast_writer():
        tmp.rmdir()  # LeRobotDataset.create refuses an existing root
        ds = LeRobotDataset.create(
            repo_id or f"hsr_sim/{suite}",
            fps=FPS,
            features=features(image_size, video, cameras),
            root=tmp,
            robot_type="hsr_sim_gripper",
            use_videos=video and bool(cams),
            image_writer_threads=1 if cams else 0,  # PNG encoding overlaps the next rollout
        )
        pool = None
        if workers > 1:
            ctx = get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
        try:
            results = pool.map(_run_job, jobs) if pool else map(_run_job, jobs)
            with bar(transient=False) as p:
                task_bar = p.add_task(f"generate {suite}", total=len(jobs), status="", visible=progress)
                for ep in results:
                    for t in range(ep.length):
                        ds.add_frame(
                            {
                                STATE_KEY: ep.states[t],
                                ENV_STATE_KEY: ep.env_states[t],
                                "action": ep.actions[t],
                                **{k: ep.images[k][t] for k in cams},
                                "subtask_index": np.array([ep.subtask[t]], dtype=np.int64),
                                "task": ep.task.instruction,
                            }
                        )
                    ds.save_episode()
                    meta_eps.append(
                        {
                            "episode_index": len(meta_eps),
                            "task": ep.task.name,
                            "instruction": ep.task.instruction,
                            "seed": ep.seed,
                            "attempts": ep.attempts,
                            "length": ep.length,
                            "subtask_boundaries": ep.boundaries(),
                        }
                    )
                    n_frames += ep.length
                    retries += ep.attempts - 1
                    p.update(task_bar, advance=1, status=f"{n_frames} frames")
        except BaseException:  # Ctrl-C / error: the temp dir goes, so never wait on lerobot's writers
            abandon_recording(ds)
            raise
        finally:
            if pool:
                pool.shutdown(cancel_futures=True)
            close_envs()
        ds.finalize()
        images = tmp / "images"  # lerobot leaves empty PNG staging folders behind in video mode
        if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
            shutil.rmtree(images)
        meta = {
            "schema_version": 1,
            "suite": suite,
            "seed": seed,
            "image_size": image_size,
            "cameras": list(cams),
            "fps": FPS,
            "environment_state": layout().to_dict(),
            "episodes_per_task": episodes_per_task,
            "tasks": [t.to_dict() for t in specs],
            "episodes": meta_eps,
        }
        (tmp / "meta" / "hsr_sim.json").write_text(json.dumps(meta, indent=1))
    secs = time.perf_counter() - t0
    return GenerateResult(
        out, suite, len(specs), len(jobs), n_frames, retries, secs, n_frames / max(secs, 1e-9)
    )


def read_sim_meta(root: str | Path) -> dict:
    """``meta/hsr_sim.json`` of a generated dataset."""
    p = Path(root) / "meta" / "hsr_sim.json"
    if not p.exists():
        raise HsrError(f"{p}: not found (not a dataset written by 'hsr-curate sim generate')")
    return json.loads(p.read_text())
