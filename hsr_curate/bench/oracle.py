"""The ``oracle`` reference: the prior's ground-truth subtask segments for a target.

It reads ``meta/hsr_sim.json`` — the simulator's record of which subtask every prior frame belongs
to — which no retrieval method may read. Its only use is to show the benchmark's headroom: what
co-training on exactly the relevant prior data achieves. For each target subtask it keeps the prior
segments of the closest matching subtasks: same skill, object and destination when the prior has
them, else same skill and destination, else same skill and object, else the same skill.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.bench.variants import ORACLE
from hsr_curate.errors import DataError
from hsr_curate.sim.generate import read_sim_meta
from hsr_curate.sim.tasks import Subtask, TaskSpec

#: match levels, best first: which subtask fields must agree with the target's
MATCH_LEVELS: tuple[tuple[str, ...], ...] = (
    ("skill", "obj", "target"),
    ("skill", "target"),
    ("skill", "obj"),
    ("skill",),
)


def _key(s: Subtask, fields: tuple[str, ...]) -> tuple:
    return tuple(getattr(s, f) for f in fields)


def oracle_segments(
    prior_root: str | Path, target: TaskSpec, first_subtask_only: bool = False
) -> tuple[pd.DataFrame, list[dict]]:
    """Manifest rows (``episode_index``, ``from_frame``, ``to_frame``, ``subtask``) of the ground-truth
    segments for each of ``target``'s subtasks (or its first one only), and per subtask the match
    level used."""
    meta = read_sim_meta(prior_root)
    specs = {t["name"]: TaskSpec.from_dict(t) for t in meta["tasks"]}
    pieces = []  # (episode, subtask spec, [from, to))
    for ep in meta["episodes"]:
        spec = specs[ep["task"]]
        for sub, (a, b) in zip(spec.subtasks, ep["subtask_boundaries"], strict=True):
            if b > a:
                pieces.append((int(ep["episode_index"]), sub, int(a), int(b)))
    rows, used = [], []
    wanted = target.subtasks[:1] if first_subtask_only else target.subtasks
    for j, want in enumerate(wanted):
        for fields in MATCH_LEVELS:
            hit = [p for p in pieces if _key(p[1], fields) == _key(want, fields)]
            if hit:
                rows += [(e, a, b, j) for e, _, a, b in hit]
                used.append({"subtask": want.instruction, "match": "+".join(fields), "segments": len(hit)})
                break
        else:
            used.append({"subtask": want.instruction, "match": "none", "segments": 0})
    if not rows:
        raise DataError(
            f"{prior_root}/meta/hsr_sim.json: no prior segment matches any subtask of {target.name}"
        )
    df = pd.DataFrame(rows, columns=["episode_index", "from_frame", "to_frame", "subtask"])
    # a segment relevant to two subtasks is kept once, attributed to the first
    df = df.sort_values(["episode_index", "from_frame", "subtask"]).drop_duplicates(
        ["episode_index", "from_frame"]
    )
    return df.reset_index(drop=True).astype({c: np.int64 for c in df.columns}), used


def write_oracle(prior: Path, spec: TaskSpec, out: Path, first_subtask_only: bool = False) -> None:
    """The ``oracle`` (or ``oracle-first``) reference's retrieval dir (ground-truth segments from
    ``meta/hsr_sim.json``)."""
    from hsr_curate.console import dumps
    from hsr_curate.data import open_dataset
    from hsr_curate.data.manifest import write_manifest
    from hsr_curate.fsutil import atomic_dir

    src = open_dataset(prior)
    rows, used = oracle_segments(prior, spec, first_subtask_only)
    frames = int((rows["to_frame"] - rows["from_frame"]).sum())
    rows = rows.assign(stage=ORACLE, source=src.repo_id, source_revision=src.revision,
                       subtask=[spec.subtasks[j].instruction for j in rows["subtask"]])  # fmt: skip
    summary = {
        "schema_version": 1,
        "method": ORACLE,
        "subtasks": "first" if first_subtask_only else "all",
        "ground_truth": "meta/hsr_sim.json subtask boundaries (an oracle input; no method reads it)",
        "prior": {"root": str(src.root), "repo_id": src.repo_id, "revision": src.revision},
        "target": {"task": spec.instruction},
        "stages": {
            ORACLE: {
                "frames": frames,
                "segments": len(rows),
                "episodes": int(rows["episode_index"].nunique()),
            }
        },
        "final_stage": ORACLE,
        "match": used,
    }
    with atomic_dir(out) as tmp:
        write_manifest(tmp, rows, {k: summary[k] for k in ("method", "prior", "target", "final_stage")})
        (tmp / "retrieval.json").write_text(dumps(summary))
