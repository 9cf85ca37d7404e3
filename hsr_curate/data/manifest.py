"""Provenance of a written subset: which source frames each retrieved episode came from.

``manifest.parquet`` has one row per written segment (source, revision, source episode, episode-
local ``[from_frame, to_frame)``, retrieval set (column ``stage``), subtask, score, weight);
``manifest.json`` holds the summary. Together they let anyone re-derive a retrieved dataset from
the prior, or audit it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from hsr_curate.data.source import Segment
from hsr_curate.errors import DataError
from hsr_curate.fsutil import atomic_file, write_text_atomic

SCHEMA_VERSION = 1
MANIFEST_COLUMNS: dict[str, str] = {
    "source": "string",
    "source_revision": "string",
    "episode_index": "int64",
    "from_frame": "int64",
    "to_frame": "int64",
    "stage": "string",
    "subtask": "string",
    "score": "float64",
    "weight": "float64",
}
#: the manifest's ``stage`` column names the *retrieval set* a row is in (the column keeps its
#: documented name); each set and the subset dir it is copied to, in the order sets are written
#: and reported. HSR writes ``lang`` (D_lang) then ``rerank`` (D_rerank); a baseline writes one set
#: named for its method, into ``d_lang/``, the dir ``train`` reads as a single-set method's
#: retrieved data (so training on a baseline reads what it always did).
RETRIEVAL_SETS: dict[str, str] = {
    "lang": "d_lang",
    "rerank": "d_rerank",
    "br": "d_lang",
    "flow": "d_lang",
    "iwr": "d_lang",
    "strap": "d_lang",
    "random": "d_lang",
    "all": "d_lang",
    "oracle": "d_lang",
}


def subset_dir(retrieval_set: str) -> str | None:
    """The subset dir (``d_lang``/``d_rerank``) of a manifest ``stage`` label; None if unknown."""
    return RETRIEVAL_SETS.get(str(retrieval_set))


_OPTIONAL_DEFAULTS = {"source_revision": None, "stage": "", "subtask": "", "score": np.nan, "weight": 1.0}


def _validate(df: pd.DataFrame, where: str) -> pd.DataFrame:
    missing = [c for c in MANIFEST_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{where}: manifest columns missing: {missing}")
    try:
        df = df.astype(MANIFEST_COLUMNS)
    except (TypeError, ValueError) as e:
        raise DataError(f"{where}: manifest column has the wrong type ({e})") from e
    bad = df[(df["from_frame"] < 0) | (df["to_frame"] <= df["from_frame"])]
    if len(bad):
        r = bad.iloc[0]
        raise DataError(
            f"{where}: row {bad.index[0]}: frames [{r.from_frame}, {r.to_frame}) of episode "
            f"{r.episode_index} are not a non-empty range (from_frame, to_frame)"
        )
    return df


def write_manifest(out_dir: str | Path, rows: pd.DataFrame, summary: dict) -> tuple[Path, Path]:
    """Write ``out_dir/manifest.parquet`` and ``out_dir/manifest.json`` atomically.

    ``rows`` needs ``source``, ``episode_index``, ``from_frame``, ``to_frame``; the other manifest
    columns default (no revision, empty stage/subtask, NaN score, weight 1). Extra columns are kept.
    """
    out_dir = Path(out_dir)
    df = rows.copy().reset_index(drop=True)
    for col, default in _OPTIONAL_DEFAULTS.items():
        if col not in df.columns:
            df[col] = default
    df = _validate(df, str(out_dir / "manifest.parquet"))
    df = df[list(MANIFEST_COLUMNS) + [c for c in df.columns if c not in MANIFEST_COLUMNS]]
    lengths = df["to_frame"] - df["from_frame"]
    info = {
        "n_segments": len(df),
        "n_frames": int(lengths.sum()),
        "n_source_episodes": int(df[["source", "episode_index"]].drop_duplicates().shape[0]),
        "sources": sorted(df["source"].dropna().unique().tolist()),
        "stages": {str(k): int(v) for k, v in df["stage"].value_counts().sort_index().items()},
        **summary,
        "schema_version": SCHEMA_VERSION,
    }
    pq_path, js_path = out_dir / "manifest.parquet", out_dir / "manifest.json"
    with atomic_file(pq_path) as tmp:
        df.to_parquet(tmp, index=False)
    write_text_atomic(js_path, json.dumps(info, indent=2, default=str) + "\n")
    return pq_path, js_path


def read_manifest(path: str | Path) -> pd.DataFrame:
    """Read ``manifest.parquet`` (or the directory holding it) and check its columns."""
    p = Path(path)
    if p.is_dir():
        p = p / "manifest.parquet"
    if not p.is_file():
        raise DataError(f"{p}: manifest not found")
    try:
        df = pd.read_parquet(p)
    except Exception as e:  # noqa: BLE001 - a corrupt file is a user-facing data error
        raise DataError(f"{p}: cannot read manifest ({e.__class__.__name__}: {e})") from e
    return _validate(df, str(p))


def segments_from_frames(episode_index: np.ndarray, frame_index: np.ndarray) -> list[Segment]:
    """Contiguous ``[from, to)`` ranges covering a set of selected (episode, frame) pairs.

    Duplicates are ignored; a gap of one frame or a change of episode starts a new segment.
    """
    ep = np.asarray(episode_index, dtype=np.int64).ravel()
    fr = np.asarray(frame_index, dtype=np.int64).ravel()
    if ep.shape != fr.shape:
        raise DataError(f"segments_from_frames: {ep.size} episode indices but {fr.size} frame indices")
    if ep.size == 0:
        return []
    pairs = np.unique(np.stack([ep, fr], axis=1), axis=0)  # sorted by episode, then frame
    ep, fr = pairs[:, 0], pairs[:, 1]
    brk = np.nonzero((np.diff(ep) != 0) | (np.diff(fr) != 1))[0] + 1
    starts = np.concatenate(([0], brk))
    stops = np.concatenate((brk, [len(ep)]))
    return [
        Segment(int(e), int(a), int(b) + 1)
        for e, a, b in zip(ep[starts], fr[starts], fr[stops - 1], strict=True)
    ]
