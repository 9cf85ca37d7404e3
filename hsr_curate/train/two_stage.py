"""Training modes of §IV-C as data, and the one ``train()`` the CLI and the bench call.

A mode is a list of phases (:class:`PhasePlan`) over named datasets (``target``, ``d_lang``, ``d_rerank``):

* ``two-stage``: pretrain on D_lang (``pretrain_on: rerank``: D_rerank), then finetune on
  D_target ∪ D_rerank (``finetune_on``: or D_target ∪ D_lang, or D_target only). The paper's
  real-robot recipe is ``pretrain_on: rerank`` + ``finetune_on: target``: pretrain on the reranked
  top ~3 % of prior frames, then finetune on the target alone;
* ``cotrain``: one phase on D_target ∪ D_retrieved (D_rerank if present, else D_lang);
* ``bc``: D_target only.

Every mode runs ``pretrain_steps + finetune_steps`` steps in total, so comparisons are fair.
Whenever target data is mixed with retrieved data, a batch draws ``target_ratio`` of its samples
from the target (5 demos would otherwise drown in thousands of retrieved frames). Backends (the
bundled policy here, lerobot policies in :mod:`hsr_curate.train.lerobot_adapter`) receive the
phase plans and the opened datasets; they do not know which mode produced them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.cache import file_fingerprint, stable_hash
from hsr_curate.config import TrainConfig
from hsr_curate.console import warn
from hsr_curate.data import Source, open_dataset
from hsr_curate.data.compat import check_retrieved
from hsr_curate.data.manifest import subset_dir
from hsr_curate.errors import ConfigError, DataError, HsrError
from hsr_curate.fsutil import atomic_dir, check_writable, keep_resumable, write_text_atomic
from hsr_curate.train.run_result import PhasePlan, RunResult, describe_stages, short_segment_notes


@dataclass
class TrainSet:
    """A dataset a phase trains on: a whole LeRobot dataset, or frame ranges of one.

    ``segments`` (episode_index, from_frame, to_frame) comes from a ``retrieve --no-copy`` output's
    ``manifest.parquet``: training then reads those ranges straight from the prior (each range its
    own episode, exactly what the copied subset would hold) instead of from a copy.
    """

    src: Source
    segments: pd.DataFrame | None = None
    #: frames read past each segment's end for its last frames' action chunks only (never sampled:
    #: their weight is 0); ``train --retrieved-actions source`` sets it to the chunk minus one
    context: int = 0

    @property
    def num_episodes(self) -> int:
        return int(self.src.num_episodes if self.segments is None else len(self.segments))

    @functools.cached_property
    def _read_to(self) -> np.ndarray | None:
        """Per segment, the episode-local end of what is read: its end plus ``context``, capped at
        the episode's end."""
        if self.segments is None or not self.context:
            return None
        ep_len = self.src.episodes.set_index("episode_index")["length"]
        limit = ep_len.loc[self.segments["episode_index"].to_numpy()].to_numpy()
        return np.minimum(self.segments["to_frame"].to_numpy() + self.context, limit)

    @property
    def sampled_frames(self) -> int | None:
        """Frames that are sampled as observations, when it differs from the frames read (context)."""
        if self._read_to is None:
            return None
        return int((self.segments["to_frame"] - self.segments["from_frame"]).sum())

    def fingerprint(self) -> str:
        seg = None if self.segments is None else self.segments.to_numpy().tolist()
        w = self.frame_weights()
        return stable_hash(
            file_fingerprint(self.src.root / "meta"), file_fingerprint(self.src.root / "data"), seg,
            None if w is None else w.tolist(),  # with context, its zero-weight frames are in w
        )  # fmt: skip

    def frame_weights(self) -> np.ndarray | None:
        """Per-frame sampling weights in load order, or None when uniform (read once: the run key,
        the sampler and run.json all ask)."""
        return self._frame_weights

    @functools.cached_property
    def _frame_weights(self) -> np.ndarray | None:
        """Per-frame sampling weights in load order, or None when uniform.

        IWR's importance weights reach training this way: a copied subset carries
        ``sample_weights.parquet`` (``index`` = its own global frame index; frames absent weigh 1),
        a ``--no-copy`` manifest a ``weight`` per segment. Frames load in global-index order.
        """
        from hsr_curate.export.weights import WEIGHTS_FILE

        if self.segments is not None:
            has_w = "weight" in self.segments.columns
            if not has_w and self._read_to is None:
                return None
            n = len(self.segments)
            w = self.segments["weight"].to_numpy(np.float64) if has_w else np.ones(n)
            lo, hi = self.segments["from_frame"].to_numpy(), self.segments["to_frame"].to_numpy()
            read_to = hi if self._read_to is None else self._read_to
            # per segment: its frames at their weight, then its context frames at 0
            out = np.concatenate(
                [
                    np.r_[np.full(b - a, wi), np.zeros(r - b)]
                    for wi, a, b, r in zip(w, lo, hi, read_to, strict=True)
                ]
            )
        else:
            path = self.src.root / WEIGHTS_FILE
            if not path.is_file():
                return None
            try:
                table = pd.read_parquet(path, columns=["index", "weight"])
            except (OSError, ValueError, KeyError) as e:
                raise DataError(f"{path}: columns 'index' and 'weight' are needed ({e})") from e
            eps = self.src.episodes.sort_values("from_index")
            index = np.concatenate(
                [np.arange(a, a + n) for a, n in zip(eps["from_index"], eps["length"], strict=True)]
            )
            out = np.ones(len(index))
            pos = np.searchsorted(index, table["index"].to_numpy())
            known = (pos < len(index)) & (index[np.minimum(pos, len(index) - 1)] == table["index"].to_numpy())
            out[pos[known]] = table["weight"].to_numpy(np.float64)[known]
        if not np.isfinite(out).all() or (out < 0).any() or out.sum() <= 0:
            raise DataError(f"{self.src.root}: sample weights must be finite, non-negative, not all zero")
        return None if np.allclose(out, out[0]) else out

    def load(self, **kw):
        from hsr_curate.train.data import load_frames, load_segments

        if self.segments is None:
            return load_frames(self.src, **kw)
        segments = self.segments
        if self._read_to is not None:
            segments = segments.assign(to_frame=self._read_to)
        return load_segments(self.src, segments, **kw)


def plan_phases(config: TrainConfig, available: set[str]) -> list[PhasePlan]:
    """The phase plans for ``config.mode`` given which datasets exist (``target`` always does)."""
    total = config.pretrain_steps + config.finetune_steps
    r = config.target_ratio
    if not 0 < r <= 1:
        raise HsrError(f"train: target_ratio must be in (0, 1], got {r}")
    if config.mode == "bc":
        return [PhasePlan("bc", total, [("target", 1.0)])]
    if config.mode == "cotrain":
        retrieved = "d_rerank" if "d_rerank" in available else "d_lang"
        if retrieved not in available:
            raise HsrError("train --mode cotrain: the retrieval output has neither d_rerank/ nor d_lang/")
        return [PhasePlan("cotrain", total, _mix(r, retrieved))]
    pre = f"d_{config.pretrain_on}"
    if pre not in available:
        raise HsrError(
            f"train --mode two-stage --pretrain-on {config.pretrain_on}: the retrieval output has no "
            f"{pre}/ to pretrain on"
        )
    other = {"target+rerank": "d_rerank", "target+lang": "d_lang"}.get(config.finetune_on)
    if other is not None and other in available:
        fine = _mix(r, other)
    else:
        if other is not None:
            warn(f"retrieval output has no {other}/: finetuning on the target only")
        fine = [("target", 1.0)]
    return [
        PhasePlan("pretrain", config.pretrain_steps, [(pre, 1.0)]),
        PhasePlan("finetune", config.finetune_steps, fine),
    ]


def _mix(ratio: float, other: str) -> list[tuple[str, float]]:
    return [("target", ratio)] if ratio >= 1 else [("target", ratio), (other, 1.0 - ratio)]


def open_inputs(
    target: Source | str | Path, retrieved_dir: Path | None, mode: str, context: int = 0
) -> dict[str, TrainSet]:
    """Open the target and whatever of ``retrieved_dir/{d_lang,d_rerank}`` exists.

    A retrieval written with ``--no-copy`` has no subset dirs: its ``manifest.parquet`` rows are
    read from the prior named in ``retrieval.json`` instead. So are they with ``context`` (frames read
    past each segment's end for action labels: ``--retrieved-actions source``), which only the prior holds.
    """
    sets = {"target": TrainSet(target if isinstance(target, Source) else open_dataset(target))}
    if retrieved_dir is None:
        if mode != "bc":
            raise HsrError(f"train --mode {mode} needs --retrieved (a retrieval output dir)")
        return sets
    retrieved_dir = Path(retrieved_dir)
    if not retrieved_dir.is_dir():
        raise DataError(f"{retrieved_dir}: retrieval output dir does not exist")
    if context:
        if not (retrieved_dir / "manifest.parquet").is_file():
            raise DataError(
                f"{retrieved_dir}: no manifest.parquet: --retrieved-actions source reads each retrieved "
                "segment's source episode from the prior, which the manifest locates"
            )
        ranged = _manifest_sets(retrieved_dir)
        sets.update({n: dataclasses.replace(s, context=context) for n, s in ranged.items()})
        return sets
    for name in ("d_lang", "d_rerank"):
        if (retrieved_dir / name / "meta" / "info.json").is_file():
            sets[name] = TrainSet(open_dataset(retrieved_dir / name))
    if len(sets) == 1 and (retrieved_dir / "manifest.parquet").is_file():
        sets.update(_manifest_sets(retrieved_dir))
    return sets


def _manifest_sets(retrieved_dir: Path) -> dict[str, TrainSet]:
    """``d_lang`` / ``d_rerank`` as frame ranges of the prior (a ``--no-copy`` retrieval): the rows
    of the retrieval sets written to each dir (``stage`` ``lang``, or a baseline's one set, ->
    ``d_lang``; ``rerank`` -> ``d_rerank``), as ``train`` would read the copied subsets."""
    from hsr_curate.cache import dataset_files_key

    named, ranges = _manifest_ranges(retrieved_dir)
    prior = open_dataset(named["root"], revision=named.get("revision"))
    recorded = named.get("files")
    if recorded is not None and recorded != dataset_files_key(prior.root):
        # a warning, not a refusal: a copy of the prior (cp without -p) has other mtimes, same frames
        warn(
            f"{retrieved_dir / 'retrieval.json'}: the prior {prior.root} has other files than when it was "
            "retrieved from (field 'prior.files'); if its frames changed, these ranges point at other "
            "frames: re-run retrieve"
        )
    return {name: TrainSet(prior, rows) for name, rows in ranges.items()}


def _manifest_ranges(retrieved_dir: Path) -> tuple[dict, dict[str, pd.DataFrame]]:
    """The prior a ``--no-copy`` retrieval names (retrieval.json's ``prior``: root, revision, files)
    and each set's frame ranges."""
    summary_file = retrieved_dir / "retrieval.json"
    try:
        named = json.loads(summary_file.read_text())["prior"]
        if not isinstance(named["root"], str):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DataError(
            f"{summary_file}: field 'prior.root' is missing (needed to read a --no-copy retrieval)"
        ) from e
    rows = pd.read_parquet(retrieved_dir / "manifest.parquet")
    for col in ("episode_index", "from_frame", "to_frame", "stage"):
        if col not in rows.columns:
            raise DataError(f"{retrieved_dir / 'manifest.parquet'}: column '{col}' missing")
    ranges = {}
    dirs = rows["stage"].map(subset_dir)
    for name in ("d_lang", "d_rerank"):
        r = rows[dirs == name].sort_values(["episode_index", "from_frame"])
        if len(r):
            cols = ["episode_index", "from_frame", "to_frame"] + (["weight"] if "weight" in r.columns else [])
            ranges[name] = r[cols].reset_index(drop=True)
    return named, ranges


def training_data_key(retrieved_dir: str | Path) -> str | None:
    """A content key of what :func:`open_inputs` reads from a ``--no-copy`` retrieval (the prior and
    each set's frame ranges and weights): two retrievals with equal keys train on the same frames,
    whatever method wrote them or however their plans were worded. None for a retrieval with
    copied subsets (its frames would have to be hashed)."""
    retrieved_dir = Path(retrieved_dir)
    if any((retrieved_dir / name / "meta" / "info.json").is_file() for name in ("d_lang", "d_rerank")):
        return None
    named, ranges = _manifest_ranges(retrieved_dir)
    sets = {n: r.to_dict("list") for n, r in ranges.items()}
    return stable_hash(str(Path(named["root"]).resolve()), named.get("revision"), sets)


def work_dir_for(out: Path) -> Path:
    """Where an unfinished run keeps its checkpoints (beside ``out``, so resuming finds it)."""
    return out.with_name(out.name + ".partial")


def _checkpoint(work: Path) -> Path | None:
    """The resumable checkpoint in ``work``, or None: a ``.partial`` without one holds no training
    progress, so it may be replaced or removed without asking."""
    last = work / "checkpoints" / "last"
    return last if (last / "trainer.pt").is_file() else None


def _checkpoint_step(last: Path) -> int | None:
    """The step ``last`` was saved at (the bundled policy's ``policy.json``, else ``trainer.pt``),
    None when unreadable: it only words a refusal."""
    with contextlib.suppress(OSError, ValueError, TypeError, KeyError):
        return int(json.loads((last / "policy.json").read_text())["step"])
    try:
        import torch

        return int(torch.load(last / "trainer.pt", weights_only=False, map_location="cpu")["step"])
    except Exception:  # noqa: BLE001 - a damaged checkpoint is refused all the same, without its step
        return None


def _prepare_work_dir(work: Path, key: str, overwrite: bool) -> None:
    """Reuse ``work`` for the same ``key``; replace it when it holds no checkpoint (nothing to lose)
    or with ``overwrite``; else refuse, since it holds another run's training progress."""
    keyfile = work / "run_key.json"
    if work.exists():
        old = None
        with contextlib.suppress(OSError, ValueError, AttributeError):
            old = json.loads(keyfile.read_text()).get("key")
        if old == key:
            return
        last = _checkpoint(work)
        if last is not None and not overwrite:
            step = _checkpoint_step(last)
            at = f" at step {step}" if step is not None else ""
            raise HsrError(
                f"{work}: holds a checkpoint{at} of a run with other config/data (rerun that run's command "
                "to resume it, or pass --overwrite to discard it)"
            )
        shutil.rmtree(work)
    work.mkdir(parents=True)
    write_text_atomic(keyfile, json.dumps({"key": key}))


def train(
    target: Source | str | Path,
    retrieved_dir: str | Path | None,
    config: TrainConfig,
    out: str | Path,
    overwrite: bool = False,
    show_progress: bool = True,
    stop_after: int | None = None,
) -> RunResult:
    """Train a policy per ``config`` and write its checkpoint to ``out``.

    Resumable: checkpoints go to ``<out>.partial/checkpoints/last``; re-running with the same data
    and config continues from there. ``stop_after`` ends early after that many steps (the run stays
    in ``.partial`` and the result's ``total_steps`` says how far it got). A run that fails or is
    interrupted before its first checkpoint removes its ``.partial``: nothing is lost, and nothing
    then blocks a rerun with corrected flags.
    """
    out = Path(out)
    check_writable(
        out, overwrite, inputs=[target if not isinstance(target, Source) else target.root, retrieved_dir]
    )
    if config.retrieved_actions == "source" and config.policy != "bundled":
        raise ConfigError(
            f"--retrieved-actions source: the bundled policy only (--policy {config.policy} reads the "
            "written subsets, whose segments are episodes)"
        )
    context = config.chunk - 1 if config.retrieved_actions == "source" else 0
    sets = open_inputs(
        target, Path(retrieved_dir) if retrieved_dir is not None else None, config.mode, context
    )
    check_retrieved(
        {n: s.src for n, s in sets.items()}, retrieved_dir
    )  # the fps / dims check retrieve applies
    plans = plan_phases(config, set(sets))
    used = sorted(
        {n for p in plans if p.steps > 0 for n, _ in p.parts}, key=["target", "d_lang", "d_rerank"].index
    )
    sets = {n: sets[n] for n in used}
    key = stable_hash(config.model_dump(mode="json"), {n: s.fingerprint() for n, s in sets.items()})
    if config.pretrained and Path(config.pretrained).is_dir():
        # the checkpoint's content, not only its path: a retrained base never resumes a stale run
        key = stable_hash(key, file_fingerprint(Path(config.pretrained)))
    work = work_dir_for(out)
    _prepare_work_dir(work, key, overwrite)
    try:
        result = _run(sets, plans, config, out, work, overwrite, show_progress, stop_after)
    except BaseException as e:
        # a run that failed before its first checkpoint leaves nothing to block the corrected rerun
        if _checkpoint(work) is None:
            shutil.rmtree(work, ignore_errors=True)
        elif isinstance(e, KeyboardInterrupt):
            keep_resumable(work)  # the CLI's line then says it was kept, not "nothing written"
        raise
    if result.total_steps >= sum(p.steps for p in plans):
        write_text_atomic(out / "run.json", json.dumps(result.to_json(), indent=2, default=str))
        shutil.rmtree(work, ignore_errors=True)
    return result


def _run(sets, plans, config: TrainConfig, out, work, overwrite, show_progress, stop_after) -> RunResult:
    t0 = time.perf_counter()
    with torch_threads(config.threads):
        if config.policy == "bundled":
            result = _train_bundled(sets, plans, config, out, work, overwrite, show_progress, stop_after)
        elif config.policy.startswith("lerobot:"):
            from hsr_curate.train.lerobot_adapter import train_lerobot

            if any(s.segments is not None for s in sets.values()):
                raise HsrError(
                    f"train --policy {config.policy}: lerobot trains on copied subsets; "
                    "re-run retrieve without --no-copy"
                )
            srcs = {n: s.src for n, s in sets.items()}
            result = train_lerobot(srcs, plans, config, out, work, overwrite, show_progress, stop_after)
        else:
            raise HsrError(
                f"train: unknown policy '{config.policy}' (bundled, lerobot:act, lerobot:diffusion, ...)"
            )
    result.seconds = time.perf_counter() - t0
    return result


@dataclass(frozen=True)
class _View:
    """A dataset as one phase sees it: its own instructions, or relabelled with the target's."""

    name: str
    relabeled: bool


def _mixed(plan: PhasePlan) -> bool:
    return len(plan.parts) > 1 and any(n == "target" for n, _ in plan.parts)


def _relabeled(plan: PhasePlan, name: str, views: list[_View]) -> bool:
    return name != "target" and _mixed(plan) and _View(name, True) in views


def pool_views(plans: list[PhasePlan], relabel: bool) -> list[_View]:
    """The pool's datasets, in a fixed order: retrieved data in a phase *with* the target (finetune,
    co-train) is trained as the target task when ``relabel`` (``retrieved_task: target``); a phase of
    prior data alone (two-stage pretraining) keeps the prior's own instructions."""
    out: list[_View] = []
    for p in plans:
        if p.steps <= 0:
            continue
        for n, _ in p.parts:
            v = _View(n, relabel and n != "target" and _mixed(p))
            if v not in out:
                out.append(v)
    return out


def target_instruction(target: Source) -> str:
    """The one instruction of a single-task target (what relabelled retrieved data is trained as)."""
    tasks = list(dict.fromkeys(str(t) for t in target.episodes["task"]))
    if len(tasks) != 1:
        raise HsrError(
            f"{target.root}: target has {len(tasks)} tasks; retrieved data can be trained as the target "
            "task only for a single-task target (pass --retrieved-task own to keep its instructions)"
        )
    return tasks[0]


def relabel_frames(frames, task: str):
    """``frames`` with every frame's instruction replaced by ``task``."""
    from hsr_curate.train.data import FrameData

    return FrameData(
        images=frames.images, state=frames.state, action=frames.action,
        task_index=np.zeros(len(frames), np.int64), tasks=[task], episode=frames.episode,
        ep_end=frames.ep_end, cameras=frames.cameras,
    )  # fmt: skip


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run with ``n`` torch threads (None: unchanged), restoring the previous count after.

    A fixed count makes a run's low bits reproducible: the thread count changes how BLAS splits
    its sums, and so which of two almost-equal actions a policy takes.
    """
    if n is None:
        yield
        return
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


def _train_bundled(
    sets: dict[str, TrainSet], plans, config: TrainConfig, out, work, overwrite, show_progress, stop_after
) -> RunResult:
    from hsr_curate.console import progress
    from hsr_curate.text import get_embedder
    from hsr_curate.train.data import concat_frames
    from hsr_curate.train.policy import BundledConfig, Normalizer, read_checkpoint, save_checkpoint
    from hsr_curate.train.trainer import FitOptions, Phase, Pool, fit, write_log

    tgt = sets["target"].src
    lowdim = config.obs == "lowdim"
    use_images = config.use_images and not lowdim
    cams = sorted(tgt.mapping.present_images(tgt.features)) if use_images else []
    state_names = ("state", "environment_state") if lowdim else ("state",)
    loaded = {
        n: s.load(image_size=config.image_size, cameras=cams, use_images=use_images, state_names=state_names)
        for n, s in sets.items()
    }
    notes = short_segment_notes(  # a segment read with context has its labels: nothing to warn
        {n: np.unique(f.episode, return_counts=True)[1] for n, f in loaded.items() if not sets[n].context},
        config.chunk,
    )
    for note in notes:
        warn(note)
    relabel = config.retrieved_task == "target" or (
        config.retrieved_task == "auto" and len(set(sets["target"].src.episodes["task"])) == 1
    )
    views = pool_views(plans, relabel)
    task = target_instruction(sets["target"].src) if any(v.relabeled for v in views) else None
    frames = [relabel_frames(loaded[v.name], task) if v.relabeled else loaded[v.name] for v in views]
    offsets = np.cumsum([0] + [len(f) for f in frames])
    pool_frames = concat_frames(frames)
    init_state = None
    if config.pretrained:
        model0, cfg, norm, _ = read_checkpoint(Path(config.pretrained))
        if (
            cfg.state_dim != pool_frames.state.shape[1]
            or cfg.action_dim != pool_frames.action.shape[1]
            or (cfg.cameras != cams)
        ):
            raise DataError(
                f"{config.pretrained}/policy.json: state/action dims or cameras differ from the data"
            )
        init_state = model0.state_dict()
        cfg.n_action_steps, cfg.temporal_ensemble = config.n_action_steps, config.temporal_ensemble
    else:
        cfg = BundledConfig(
            state_dim=pool_frames.state.shape[1],
            action_dim=pool_frames.action.shape[1],
            cameras=cams,
            camera_keys=[tgt.key(c) for c in cams],
            state_key=tgt.key("state"),
            image_size=config.image_size,
            chunk=config.chunk,
            n_action_steps=config.n_action_steps,
            temporal_ensemble=config.temporal_ensemble,
            encoder=config.encoder,
            coord_conv=config.coord_conv,
            hidden=config.hidden,
            layer_norm=config.layer_norm,
            layers=config.layers,
            obs=config.obs,
            env_state_key=tgt.key("environment_state") if lowdim else None,
        )
        norm = Normalizer.fit(pool_frames.state, pool_frames.action)
    text = get_embedder(cfg.text_model).embed(pool_frames.tasks)
    cfg.text_dim = int(text.shape[1])
    pool = Pool(pool_frames, norm, text, cfg.chunk)
    rng = {v: np.arange(offsets[i], offsets[i + 1]) for i, v in enumerate(views)}
    weights = {n: s.frame_weights() for n, s in sets.items()}
    phases = [
        Phase(
            p.name,
            p.steps,
            [(rng[_View(n, _relabeled(p, n, views))], w) for n, w in p.parts],
            [weights[n] for n, _ in p.parts],
        )
        for p in plans
    ]
    opts = FitOptions(
        batch_size=config.batch_size,
        lr=config.lr,
        seed=config.seed,
        augment=config.augment,
        shift_pad=config.shift_pad,
        state_noise=config.state_noise,
        save_every=config.save_every,
    )
    total = sum(p.steps for p in plans)
    with progress() as bar:
        task = bar.add_task(f"train {config.mode}", total=total, status="")

        def on_step(step: int, _total: int, loss: float) -> None:
            bar.update(task, completed=step, status=f"loss {loss:.4f}")

        res = fit(
            pool, phases, cfg, norm, opts, work, init_state, on_step if show_progress else None, stop_after
        )
    sampled = {n: sets[n].sampled_frames for n in loaded}
    phase_info = describe_stages(plans, {n: sampled[n] or len(f) for n, f in loaded.items()}, sets)
    result = RunResult(
        out=out,
        mode=config.mode,
        policy="bundled",
        total_steps=res.steps_done,
        stages=phase_info,
        final_loss=res.log[-1]["loss"] if res.log else None,
        samples_per_s=res.samples_per_s,
        resumed_from=res.resumed_from,
        config=config.model_dump(mode="json"),
        notes=notes,
    )
    if res.finished:
        with atomic_dir(out, overwrite=overwrite) as tmp:
            save_checkpoint(
                tmp,
                res.model,
                cfg,
                norm,
                {"train": {"mode": config.mode, "stages": phase_info, "seed": config.seed}},
            )
            write_log(tmp / "train_log.jsonl", res.log)
    return result
