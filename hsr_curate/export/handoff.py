"""Hand a retrieval output to external trainers: as LeRobot datasets, or as a manifest of ranges.

``lerobot``: the subsets already *are* LeRobot v3 datasets; export proves it by loading each one
with ``LeRobotDataset(repo_id, root=...)`` and decoding a frame (optionally copying them to
``--out`` first) and says how to train on them. ``manifest``: frame ranges + weights against the
*source* dataset, with global ``from_index``/``to_index`` when the source is at hand, so a trainer
can sample the prior in place (:class:`hsr_curate.export.sampler.ManifestSampler`) with no copy.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd

from hsr_curate.console import warn
from hsr_curate.data.manifest import RETRIEVAL_SETS, subset_dir
from hsr_curate.errors import DataError, HsrError
from hsr_curate.export.weights import WEIGHTS_FILE, range_weights, weighted, write_weights
from hsr_curate.fsutil import atomic_dir

#: lerobot 0.6.1 has no per-frame weights; its open PR #4222 reads this file (see export/weights.py)
STATIC_WEIGHTS_USAGE = (
    "lerobot-train ... --sample_weighting.type=static --sample_weighting.weights_path={path} "
    "(lerobot PR #4222; lerobot 0.6.1 ignores per-frame weights: use hsr_curate.export.sampler)"
)


def read_retrieval(out_dir: str | Path) -> dict:
    p = Path(out_dir) / "retrieval.json"
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError as e:
        raise HsrError(f"{p}: not found (export expects an OUT_DIR written by `hsr-curate retrieve`)") from e
    except ValueError as e:
        raise DataError(f"{p}: not valid JSON ({e.__class__.__name__})") from e
    if not isinstance(data, dict):
        raise DataError(f"{p}: top level must be an object")
    return data


def find_subsets(out_dir: str | Path) -> dict[str, Path]:
    """Retrieval set -> subset dir that exists in ``out_dir`` (from retrieval.json's ``stages``, else
    every known set's default dir)."""
    out_dir = Path(out_dir)
    sets = read_retrieval(out_dir).get("stages") or {}
    found = {}
    for name in sets or RETRIEVAL_SETS:
        dirname = (sets.get(name) or {}).get("dir") or subset_dir(name) or f"d_{name}"
        if (out_dir / dirname / "meta" / "info.json").is_file() and out_dir / dirname not in found.values():
            found[name] = out_dir / dirname
    return found


def export_inputs(out_dir: str | Path) -> list[Path]:
    """What an export's ``--out`` may not be, contain or sit inside: the retrieval's subsets and files,
    and the prior and target datasets it names (``--out data/prior --overwrite`` would replace them).

    The files rather than OUT_DIR itself, so the default ``OUT_DIR/export_manifest`` stays allowed.
    """
    out_dir = Path(out_dir)
    summ = read_retrieval(out_dir)
    roots = [d.get("root") for d in (summ.get("prior"), summ.get("target")) if isinstance(d, dict)]
    files = [out_dir / n for n in ("retrieval.json", "manifest.parquet", "manifest.json")]
    return [*find_subsets(out_dir).values(), *files, *(Path(r) for r in roots if isinstance(r, str) and r)]


def train_command(root: Path, repo_id: str, policy: str = "act") -> str:
    """A ``lerobot-train`` line for a local LeRobot dataset (what lerobot 0.6.1 accepts)."""
    extra = " --policy.pretrained_backbone_weights=null" if policy == "act" else ""
    return (
        f"lerobot-train --dataset.repo_id={repo_id} --dataset.root={root} --policy.type={policy}"
        f" --policy.push_to_hub=false{extra} --output_dir=outputs/train/{root.name}"
    )


def verify_subset(root: Path) -> dict:
    """Load with lerobot itself and decode frame 0: what a trainer will do first."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = f"local/{root.name}"
    try:
        ds = LeRobotDataset(repo_id, root=root)
        item = ds[0]
    except Exception as e:  # noqa: BLE001 - lerobot raises many types; one line for the user
        raise DataError(f"{root}: LeRobotDataset cannot load it ({e.__class__.__name__}: {e})") from e
    out = {
        "root": str(root),
        "repo_id": repo_id,
        "episodes": int(ds.num_episodes),
        "frames": int(ds.num_frames),
        "fps": int(ds.fps),
        "features": sorted(ds.features),
        "item_keys": sorted(item),
        "train": train_command(root, repo_id),
    }
    if (root / WEIGHTS_FILE).is_file():
        out["sample_weights"] = str(root / WEIGHTS_FILE)
        out["sample_weights_usage"] = STATIC_WEIGHTS_USAGE.format(path=root / WEIGHTS_FILE)
    return out


def export_lerobot(out_dir: str | Path, dest: str | Path | None = None, overwrite: bool = False) -> dict:
    """Verify every subset loads as a LeRobot dataset; with ``dest``, copy them there first."""
    out_dir = Path(out_dir)
    subsets = find_subsets(out_dir)
    if not subsets:
        raise HsrError(f"{out_dir}: no subsets to export (d_lang/, d_rerank/ missing; was it --no-copy?)")
    if dest is not None:
        dest = Path(dest)
        with atomic_dir(dest, overwrite=overwrite, inputs=export_inputs(out_dir)) as tmp:
            for root in subsets.values():
                shutil.copytree(root, tmp / root.name, ignore=shutil.ignore_patterns("images", ".*"))
            for name in ("retrieval.json", "manifest.parquet", "manifest.json"):
                if (out_dir / name).is_file():
                    shutil.copy2(out_dir / name, tmp / name)
        subsets = {s: dest / p.name for s, p in subsets.items()}
    return {
        "format": "lerobot",
        "out": str(dest or out_dir),
        "subsets": {s: verify_subset(p) for s, p in subsets.items()},
    }


def _source_offsets(summ: dict) -> pd.DataFrame | None:
    """The prior's episode table (global index offsets) if its root is still on disk."""
    prior = summ.get("prior") or {}
    root = prior.get("root")
    if not root or not (Path(root) / "meta" / "info.json").is_file():
        return None
    from hsr_curate.data import open_dataset

    return open_dataset(root).episodes[["episode_index", "from_index", "length"]]


def export_manifest(
    out_dir: str | Path, dest: str | Path | None = None, stage: str | None = None, overwrite: bool = False
) -> dict:
    """``dest/manifest.parquet`` + ``manifest.json``: the chosen stage's ranges against the source."""
    from hsr_curate.data import read_manifest, write_manifest

    out_dir = Path(out_dir)
    summ = read_retrieval(out_dir)
    rows = read_manifest(out_dir)
    stage = stage or summ.get("final_stage") or (rows["stage"].iloc[-1] if len(rows) else None)
    if stage != "all":
        rows = rows[rows["stage"] == stage]
    if rows.empty:
        raise HsrError(f"{out_dir / 'manifest.parquet'}: no rows for stage '{stage}'")
    rows = rows.sort_values(["stage", "episode_index", "from_frame"]).reset_index(drop=True)
    eps = _source_offsets(summ)
    eps_root = (summ.get("prior") or {}).get("root")
    if eps is not None:
        eps = eps.set_index("episode_index")
        missing = sorted(set(rows["episode_index"]) - set(eps.index))
        if missing:
            raise DataError(
                f"{out_dir / 'manifest.parquet'}: episodes {missing[:5]} not in the prior {eps_root}"
            )
        too_long = rows["to_frame"].to_numpy() > eps.loc[rows["episode_index"], "length"].to_numpy()
        if too_long.any():
            raise DataError(
                f"{out_dir / 'manifest.parquet'}: row {int(too_long.argmax())}: to_frame past the episode end"
            )
        base = eps.loc[rows["episode_index"], "from_index"].to_numpy()
        rows["from_index"] = base + rows["from_frame"].to_numpy()
        rows["to_index"] = base + rows["to_frame"].to_numpy()
    else:
        warn(f"{out_dir}: prior root not found; exporting episode-local ranges only (no from_index/to_index)")
    dest = Path(dest) if dest is not None else out_dir / "export_manifest"
    prior = summ.get("prior") or {}
    info = {
        "format": "hsr-curate manifest export",
        "method": summ.get("method"),
        "stage": stage,
        "source": {k: prior.get(k) for k in ("repo_id", "revision", "root", "episodes", "frames", "fps")},
        "target": {k: (summ.get("target") or {}).get(k) for k in ("repo_id", "task")},
        "global_index": eps is not None,
        "columns": {
            "from_frame/to_frame": "episode-local [from, to) in the source episode",
            "from_index/to_index": "global [from, to) row index in the source dataset",
            "weight": "per-frame sampling weight of the range",
        },
        "usage": "hsr_curate.export.sampler.ManifestSampler.from_manifest(path) over "
        "LeRobotDataset(source repo_id, root=source root)",
    }
    with_weights = eps is not None and stage != "all" and weighted(rows)  # one stage: no overlaps
    if with_weights:
        info["sample_weights"] = STATIC_WEIGHTS_USAGE.format(path=dest / WEIGHTS_FILE)
    with atomic_dir(dest, overwrite=overwrite, inputs=export_inputs(out_dir)) as tmp:
        write_manifest(tmp, rows, info)
        if with_weights:  # per frame, on the source's global index: train on the prior in place
            lengths = (rows["to_index"] - rows["from_index"]).to_numpy()
            write_weights(
                tmp / WEIGHTS_FILE, range_weights(rows["from_index"].to_numpy(), lengths, rows["weight"])
            )
    return {
        "format": "manifest",
        "out": str(dest),
        "stage": stage,
        "rows": len(rows),
        "frames": int((rows["to_frame"] - rows["from_frame"]).sum()),
        "global_index": eps is not None,
        "files": [str(dest / "manifest.parquet"), str(dest / "manifest.json")]
        + ([str(dest / WEIGHTS_FILE)] if with_weights else []),
    }
