"""Skill confidence C(s) (§IV-A): how reliably can a policy learn a skill from the prior?

The prior is split by episode into train/validation, stratified by skill; a policy is trained on
the train split; each validation trajectory gets its mean per-step BC loss L_traj. Per skill,
L_val(s) = mean L_traj over its validation trajectories and H(s) = their mean length. Both are
min-max normalised across skills (all equal → 0) and C(s) = exp(-alpha·L̃(s) - beta·H̃(s)): hard,
long skills get low confidence, so the planner prefers decompositions into skills that transfer.

A skill with a single episode cannot be validated without losing its only training example: its
episode stays in the train split, ``n_val`` is 0, H(s) is that episode's length and L_val(s) is
imputed as the largest measured L_val (the pessimistic choice). ``score.json`` in the scored dir
flags it (``imputed``), with the split and every validation loss.

The arithmetic (:func:`split_by_skill`, :func:`confidence_scores`) is pure and tested by hand; the
trained model is cached by (dataset fingerprint, train split, config), so re-scoring with new
alpha/beta costs only the loss evaluation.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.cache import cache_root, dataset_files_key, stable_hash
from hsr_curate.config import ScoreConfig, TrainConfig
from hsr_curate.console import dumps, info
from hsr_curate.errors import DataError, HsrError
from hsr_curate.fsutil import atomic_cache_dir, atomic_dir, check_writable, output_lock

SCORE_FILE = "score.json"


@dataclass(frozen=True)
class ScoreResult:
    """What ``score`` wrote and measured: ``score.json`` holds exactly this, and so does ``--json``."""

    out: Path  # the scored skills dir (skills.json with confidence, score.json)
    prior: Path
    skills_dir: Path  # the input skills dir (never modified)
    skills_key: str  # content hash of the input skills dir: which clustering was scored
    config: dict
    cache_key: str  # the finetune's key (a re-run with the same data + training settings reuses it)
    reused_finetune: bool
    episodes: dict  # episodes left out (no skill, failed)
    n_train: int
    n_val: int
    unvalidated_skills: list[int]
    val_episodes: list[int]
    val_traj_loss: dict[str, float]
    skills: list[dict]  # per skill: skill_index, name and CONFIDENCE_KEYS (+ imputed)


@dataclass
class Split:
    train: list[int]
    val: list[int]
    skill_of: dict[int, int]  # episode -> skill
    unvalidated: list[int]  # skills with fewer than 2 episodes (no validation episode)


def primary_skills(ep_skills: pd.DataFrame) -> dict[int, int]:
    """Episode → skill; an episode listed under several skills counts for its most similar one."""
    df = ep_skills.sort_values(["episode_index", "similarity"], ascending=[True, False])
    df = df.drop_duplicates("episode_index")
    return {int(e): int(s) for e, s in zip(df["episode_index"], df["skill_index"], strict=True)}


def split_by_skill(skill_of: dict[int, int], val_fraction: float, seed: int, k: int | None = None) -> Split:
    """Per skill with n >= 2 episodes: round(val_fraction·n) clipped to [1, n-1] go to validation."""
    by_skill: dict[int, list[int]] = {}
    for ep, s in sorted(skill_of.items()):
        by_skill.setdefault(s, []).append(ep)
    skills = range(k) if k is not None else sorted(by_skill)
    train, val, unvalidated = [], [], []
    for s in skills:
        eps = by_skill.get(s, [])
        if len(eps) < 2:
            unvalidated.append(int(s))
            train += eps
            continue
        n_val = min(len(eps) - 1, max(1, round(val_fraction * len(eps))))
        perm = np.random.default_rng([seed, int(s)]).permutation(len(eps))
        val += [eps[i] for i in perm[:n_val]]
        train += [eps[i] for i in perm[n_val:]]
    return Split(sorted(train), sorted(val), dict(skill_of), unvalidated)


def _minmax(x: np.ndarray) -> np.ndarray:
    lo, hi = float(np.min(x)), float(np.max(x))
    return np.zeros_like(x) if hi - lo <= 1e-12 else (x - lo) / (hi - lo)


def confidence_scores(
    l_val: dict[int, float | None],
    horizon: dict[int, float],
    n_val: dict[int, int],
    alpha: float,
    beta: float,
) -> dict[int, dict]:
    """``{skill: {L_val, H, L_norm, H_norm, C, n_val, imputed}}``; a None L_val is imputed as the max."""
    skills = sorted(horizon)
    known = [v for v in l_val.values() if v is not None]
    fill = max(known) if known else 0.0
    lv = np.array([l_val.get(s) if l_val.get(s) is not None else fill for s in skills], dtype=np.float64)
    h = np.array([horizon[s] for s in skills], dtype=np.float64)
    ln, hn = _minmax(lv), _minmax(h)
    return {
        s: {
            "L_val": float(lv[i]),
            "H": float(h[i]),
            "L_norm": float(ln[i]),
            "H_norm": float(hn[i]),
            "C": float(math.exp(-alpha * ln[i] - beta * hn[i])),
            "n_val": int(n_val.get(s, 0)),
            "imputed": l_val.get(s) is None,
        }
        for i, s in enumerate(skills)
    }


def aggregate(
    split: Split, traj_loss: dict[int, float], lengths: dict[int, int], k: int
) -> tuple[dict[int, float | None], dict[int, float], dict[int, int]]:
    """Per skill: mean validation L_traj (None without validation), mean horizon, n_val."""
    l_val, hor, n_val = {}, {}, {}
    for s in range(k):
        v = [e for e in split.val if split.skill_of[e] == s]
        alle = [e for e, sk in split.skill_of.items() if sk == s]
        n_val[s] = len(v)
        l_val[s] = float(np.mean([traj_loss[e] for e in v])) if v else None
        basis = v or alle
        hor[s] = float(np.mean([lengths[e] for e in basis])) if basis else 0.0
    return l_val, hor, n_val


# ---- the stage ----------------------------------------------------------------------------------
def _train_or_load(
    frames, train_eps: list[int], cfg: ScoreConfig, key: str, show_progress: bool, env_state_key: str | None
):
    """The bundled policy trained on the train split: from the cache, or trained and cached.

    One run trains an entry; another run with the same key waits for it and reads its result,
    instead of resuming from (and deleting) the checkpoints the first one is writing.
    """
    from hsr_curate.scale.engine import engine_from
    from hsr_curate.scale.jobs import ShardedEmbedder
    from hsr_curate.train.policy import read_checkpoint
    from hsr_curate.train.trainer import Pool

    done = cache_root() / "score" / key
    work = done.with_name(done.name + ".partial")
    # the encoding part runs on --engine (identical vectors on every engine); the finetune is one job
    text = ShardedEmbedder(None, engine=engine_from(cfg.engine)).embed(frames.tasks)

    def waiting(holder: str) -> None:
        info(f"score: waiting for the run that trains {done} ({holder})")

    with output_lock(work, wait=waiting):
        if (done / "policy.json").is_file():
            model, bcfg, norm, _ = read_checkpoint(done)
            return model, Pool(frames, norm, text, bcfg.chunk), True
        model, pool = _train(frames, train_eps, cfg, key, show_progress, env_state_key, text, done, work)
        return model, pool, False


def _train(
    frames,
    train_eps: list[int],
    cfg: ScoreConfig,
    key: str,
    show_progress: bool,
    env_state_key: str | None,
    text: np.ndarray,
    done: Path,
    work: Path,
):
    """Train the scoring policy in ``work`` (resumable) and cache it at ``done``; (model, pool)."""
    from hsr_curate.console import progress
    from hsr_curate.train.policy import BundledConfig, Normalizer, save_checkpoint
    from hsr_curate.train.trainer import FitOptions, Phase, Pool, fit

    train_idx = np.flatnonzero(np.isin(frames.episode, train_eps))
    norm = Normalizer.fit(frames.state[train_idx], frames.action[train_idx])
    policy = TrainConfig(obs=cfg.obs)  # the train stage's policy for these inputs: one set of defaults
    bcfg = BundledConfig(
        state_dim=frames.state.shape[1],
        action_dim=frames.action.shape[1],
        cameras=frames.cameras,
        text_dim=int(text.shape[1]),
        image_size=policy.image_size,
        encoder=policy.encoder,
        coord_conv=policy.coord_conv,
        chunk=policy.chunk,
        hidden=policy.hidden,
        layers=policy.layers,
        layer_norm=policy.layer_norm,
        obs=cfg.obs,
        env_state_key=env_state_key,
    )
    pool = Pool(frames, norm, text, bcfg.chunk)
    opts = FitOptions(
        batch_size=cfg.batch_size,
        lr=policy.lr,
        seed=cfg.seed,
        augment=policy.augment,
        shift_pad=policy.shift_pad,
        state_noise=policy.state_noise,
        save_every=max(1, cfg.steps // 4),
    )
    with progress() as bar:
        task = bar.add_task("score: train on the prior's train split", total=cfg.steps, status="")
        cb = (
            (lambda s, _t, loss: bar.update(task, completed=s, status=f"loss {loss:.4f}"))
            if show_progress
            else None
        )
        res = fit(pool, [Phase("score", cfg.steps, [(train_idx, 1.0)])], bcfg, norm, opts, work, on_step=cb)
    with atomic_cache_dir(done) as tmp:
        save_checkpoint(tmp, res.model, bcfg, norm, {"score": {"key": key}})
    shutil.rmtree(work, ignore_errors=True)
    return res.model, pool


def _clustering_files(d: Path) -> list[Path]:
    """The clustering's files in a skills dir: all but an earlier ``score.json``."""
    return [f for f in sorted(d.iterdir()) if f.is_file() and f.name != SCORE_FILE]


def scored_dir(skills_dir: str | Path) -> Path:
    """Where ``score`` writes when no ``out`` is given: ``<skills>-scored`` beside the input."""
    skills_dir = Path(skills_dir)
    return skills_dir.with_name(skills_dir.name + "-scored")


def run_score(
    prior: str | Path,
    skills_dir: str | Path,
    cfg: ScoreConfig,
    out: str | Path | None = None,
    overwrite: bool = False,
    show_progress: bool = True,
    mapping: str | None = None,
    success_key: str | None = None,
) -> ScoreResult:
    """Score every skill of ``skills_dir`` (read only) and write a new, scored skills dir; returns
    what it wrote and measured.

    ``out`` (default :func:`scored_dir`) is written atomically: every file of ``skills_dir``, with
    ``confidence`` filled in ``skills.json``, plus ``score.json``, which records the input dir and
    its content hash (``skills_key``) beside the finetune's ``cache_key``.

    Only episodes ``cluster`` gave a skill take part (so none without an instruction), and failed
    episodes (the mapping's success flag) are left out unless ``cfg.include_failures``: the BC loss
    of a failed demonstration says nothing about how learnable its skill is.
    """
    from hsr_curate.data import open_dataset
    from hsr_curate.skills.skillset import EPISODE_SKILLS_FILE, SkillSet
    from hsr_curate.train.data import load_frames
    from hsr_curate.train.trainer import per_frame_loss

    if cfg.policy != "bundled":
        raise HsrError(f"score --policy {cfg.policy}: only the bundled policy is supported for scoring")
    skills_dir = Path(skills_dir)
    out = scored_dir(skills_dir) if out is None else Path(out)
    ss = SkillSet.load(skills_dir)
    ep_file = skills_dir / EPISODE_SKILLS_FILE
    if not ep_file.is_file():
        raise DataError(f"{ep_file}: not found (run `hsr-curate cluster` first)")
    src = open_dataset(prior, mapping=mapping, success_key=success_key)
    check_writable(out, overwrite, inputs=[src.root, skills_dir])  # before the finetune, not after
    ss.check_source(src, ep_file)  # never score (and overwrite) another prior's skills
    skill_of = primary_skills(pd.read_parquet(ep_file))
    known = set(src.episodes["episode_index"].astype(int))
    missing = sorted(set(skill_of) - known)
    if missing:
        raise DataError(f"{ep_file}: episode_index {missing[:5]} not in prior {src.root}")
    labels = src.labels
    failed = set(labels.table.loc[~labels.table["success"], "episode_index"].astype(int))
    episodes = {
        "episodes": len(known),
        "without_skill": len(known - set(skill_of)),  # cluster left them out: no instruction
        "failed": len(failed) if labels.success_key else None,
        "success_key": labels.success_key,
        "failed_excluded": 0 if cfg.include_failures else len(failed & set(skill_of)),
    }
    if not cfg.include_failures:
        skill_of = {e: s for e, s in skill_of.items() if e not in failed}
    bad = sorted({s for s in skill_of.values() if not 0 <= s < ss.k})
    if bad:
        raise DataError(f"{ep_file}: skill_index {bad[:5]} not in skills.json (k={ss.k})")
    split = split_by_skill(skill_of, cfg.val_fraction, cfg.seed, ss.k)
    if not split.val:
        raise DataError(f"{ep_file}: no skill has 2 or more episodes, so nothing can be validated")
    lowdim = cfg.obs == "lowdim"
    frames = load_frames(
        src,
        episodes=sorted(skill_of),
        image_size=TrainConfig(obs=cfg.obs).image_size,
        use_images=cfg.use_images and not lowdim,
        state_names=("state", "environment_state") if lowdim else ("state",),
    )
    # engine: same result; include_failures: already in the split
    train_cfg = cfg.model_dump(mode="json", exclude={"alpha", "beta", "engine", "include_failures"})
    fp = dataset_files_key(src.root)
    key = stable_hash(
        "score-v1", fp, split.train, train_cfg, TrainConfig(obs=cfg.obs).model_dump(mode="json")
    )
    env_key = src.key("environment_state") if lowdim else None
    model, pool, cached = _train_or_load(frames, split.train, cfg, key, show_progress, env_key)
    val_idx = np.flatnonzero(np.isin(frames.episode, split.val))
    losses = per_frame_loss(model, pool, val_idx)
    traj = pd.Series(losses).groupby(frames.episode[val_idx]).mean().to_dict()
    lengths = src.episodes.set_index("episode_index")["length"].astype(int).to_dict()
    l_val, hor, n_val = aggregate(split, {int(e): float(v) for e, v in traj.items()}, lengths, ss.k)
    conf = confidence_scores(l_val, hor, n_val, cfg.alpha, cfg.beta)
    report = ScoreResult(
        out=out,
        prior=Path(src.root),
        skills_dir=skills_dir,
        skills_key=stable_hash(*[x for f in _clustering_files(skills_dir) for x in (f.name, f.read_bytes())]),
        config=cfg.model_dump(mode="json"),
        cache_key=key,
        reused_finetune=cached,
        episodes=episodes,
        n_train=len(split.train),
        n_val=len(split.val),
        unvalidated_skills=split.unvalidated,
        val_episodes=split.val,
        val_traj_loss={str(int(e)): float(v) for e, v in traj.items()},
        skills=[{"skill_index": s, "name": ss.names[s], **conf[s]} for s in range(ss.k)],
    )
    with atomic_dir(out, overwrite=overwrite, inputs=[src.root, skills_dir]) as tmp:
        for f in _clustering_files(skills_dir):  # the clustering's files travel with the scores
            shutil.copy2(f, tmp / f.name)
        ss.with_confidence(conf).save(tmp)
        (tmp / SCORE_FILE).write_text(dumps(report) + "\n")
    return report
