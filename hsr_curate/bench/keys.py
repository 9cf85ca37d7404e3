"""The bench's step keys: the content hash of each step's explicit inputs and config.

A step's key includes the keys of the steps it reads, so changing an input changes the key of its
step and of every step downstream of it, and nothing else (``tests/bench/test_bench_steps.py``).
These are the expressions the bench has always hashed: changing one recomputes every bench dir.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from hsr_curate.cache import stable_hash
from hsr_curate.config import BenchConfig, ClusterConfig, PlanConfig, RetrieveConfig, ScoreConfig, TrainConfig
from hsr_curate.sim.tasks import TaskSpec

#: TrainConfig fields added after bench dirs were recorded, with the value those dirs trained under:
#: hashed only when set to another value, so the recorded cells keep their keys
TRAIN_FIELDS_ADDED = {"retrieved_actions": "segment"}


def train_config_key(tcfg: TrainConfig) -> dict:
    """What a key hashes of ``tcfg``: its fields, less the added ones at their recorded value."""
    d = tcfg.model_dump(mode="json")
    for k, v in TRAIN_FIELDS_ADDED.items():
        if d.get(k) == v:
            del d[k]
    return d


def generation(cfg: BenchConfig) -> dict:
    """The settings of every generated dataset (prior and targets)."""
    return {"seed": cfg.data_seed, "image_size": cfg.image_size, "cameras": cfg.cameras}


def prior_key(cfg: BenchConfig) -> str:
    return stable_hash("prior", cfg.prior_episodes_per_task, generation(cfg))


def given_prior_key(root: Path) -> str:
    """``bench --prior DIR``: where it is and what is in it (each file's path, size and mtime under
    meta/, data/ and videos/), so a prior regenerated or edited in place re-runs every step that
    reads it instead of serving results computed from the old one."""
    from hsr_curate.cache import dataset_files_key, file_fingerprint

    root = Path(root)
    return stable_hash(str(root.resolve()), dataset_files_key(root), file_fingerprint(root / "videos"))


def target_key(cfg: BenchConfig, spec: TaskSpec) -> str:
    return stable_hash("target", spec.name, cfg.target_demos, generation(cfg))


def skills_key(prior: str, ccfg: ClusterConfig, scfg: ScoreConfig) -> str:
    return stable_hash(prior, ccfg.model_dump(mode="json"), scfg.model_dump(mode="json"))


def plan_key(skills: str, pcfg: PlanConfig, spec: TaskSpec, plan_tag: str) -> str:
    return stable_hash(skills, pcfg.model_dump(mode="json"), spec.instruction, plan_tag)


def oracle_key(prior: str, spec: TaskSpec, first_subtask_only: bool = False) -> str:
    if first_subtask_only:
        return stable_hash(prior, "oracle-first", spec.name)
    return stable_hash(prior, "oracle", spec.name)  # the key existing bench dirs hold


def retrieve_key(
    prior: str, skills: str, rcfg: RetrieveConfig, plan_text: str, spec: TaskSpec, target_demos: int
) -> str:
    from hsr_curate.retrieve.language import RULES
    from hsr_curate.retrieve.methods import get_method

    parts = [prior, skills, rcfg.model_dump(mode="json"), plan_text, spec.name, target_demos]
    if get_method(rcfg.method).ranks_language:  # a bench dir retrieved under an older rule re-retrieves
        parts.append(("language-rules", RULES))
    return stable_hash(*parts)


def base_key(prior: str, tcfg: TrainConfig) -> str:
    """The base policy's key (``--base-policy prior``): the prior and its training config."""
    return stable_hash(prior, "base", train_config_key(tcfg))


def checkpoint_key(path: Path) -> str:
    """The key of a base policy given as a checkpoint dir (``--base-policy DIR``): the bytes of its
    checkpoint files, not its path or times, so a copied checkpoint keeps every cell cached and a
    retrained one (same path, new weights) retrains them."""
    from hsr_curate.train.policy import CHECKPOINT_FILES

    digests = [(n, hashlib.sha256((Path(path) / n).read_bytes()).hexdigest()) for n in CHECKPOINT_FILES]
    return stable_hash("checkpoint", digests)


def with_base(base: str | None) -> tuple:
    """The key part for the base policy a cell starts from: none from scratch, so a cell trained
    from scratch keeps the key bench dirs made before ``--base-policy`` hold."""
    return () if base is None else (("base", base),)


def train_key(
    retrieval: str | None, tcfg: TrainConfig, spec: TaskSpec, target_demos: int, base: str | None = None
) -> str:
    """A cell's checkpoint key; its evaluation's key adds the rollouts (:attr:`Cell.eval_key`).
    ``base``: the key of the base policy the cell starts from (None: from scratch)."""
    parts = [retrieval or "none", train_config_key(tcfg), spec.name, target_demos]
    return stable_hash(*parts, *with_base(base))
