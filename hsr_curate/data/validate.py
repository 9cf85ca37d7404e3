"""Checks of a LeRobot v3 dataset's metadata against itself and its files, each one error line.

lerobot's loader reports bad metadata badly for a command line: ``fps: "abc"`` is a ``TypeError``,
``codebase_version: v2.1`` a multi-line banner, and a missing ``meta/episodes`` a download of
``local/<name>`` from the Hub. It also takes ``info.json`` on trust: a wrong feature shape or episode
count reaches training and the summaries. :func:`check_local_root` runs before lerobot on a local
root, :func:`check_files` after it; together they cost O(episodes) plus the data files' footers and
one data row.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hsr_curate.errors import DataError

CAMERA_DTYPES = ("image", "video")
#: what a local root must hold besides meta/info.json, and the info.json count that makes lerobot
#: read it (lerobot skips tasks / episodes when the count is 0). Not data/: a metadata-only root
#: (a Hub prior whose data the engine reads from hf:// URLs, scale.shards) is a valid input.
LAYOUT = (
    ("meta/tasks.parquet", "total_tasks", "meta/tasks.parquet"),
    ("meta/episodes", "total_episodes", "meta/episodes/*.parquet"),
)


def _got(info: dict, key: str) -> str:
    return f"got {info[key]!r}" if key in info else "missing"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


#: the dataset format this tool reads: lerobot's ``CODEBASE_VERSION`` (a test keeps them equal), not
#: imported from it, since importing lerobot costs seconds and the report opens datasets without it
CODEBASE_VERSION = "v3.0"


def _check_version(path: Path, info: dict) -> None:
    """Refuse other major versions here: lerobot's own refusal is a multi-line banner."""
    v = info.get("codebase_version")
    m = re.fullmatch(r"v?(\d+)(\.\d+)*", v) if isinstance(v, str) else None
    if m is None:
        raise DataError(
            f"{path}: field 'codebase_version' must be a version like '{CODEBASE_VERSION}' "
            f"({_got(info, 'codebase_version')})"
        )
    major, wanted = int(m.group(1)), int(CODEBASE_VERSION.lstrip("v").split(".")[0])
    if major != wanted:
        root = path.parent.parent
        how = (
            "convert with lerobot's convert_dataset_v21_to_v30 script: python -m "
            f"lerobot.scripts.convert_dataset_v21_to_v30 --repo-id=local/{root.name} --root={root} "
            "--push-to-hub=false"
            if major < wanted
            else "upgrade lerobot to read it"
        )
        raise DataError(
            f"{path}: field 'codebase_version' is '{v}'; this tool reads LeRobot {CODEBASE_VERSION} "
            f"datasets ({how})"
        )


def check_info(path: Path, info: dict) -> None:
    """The ``info.json`` fields this tool relies on (codebase_version, fps, features with their
    dtype and shape, the total_* counts), in one place, before lerobot parses them."""
    if not isinstance(info, dict):
        raise DataError(f"{path}: not a JSON object (got {type(info).__name__})")
    _check_version(path, info)
    fps = info.get("fps")
    if not isinstance(fps, int | float) or isinstance(fps, bool) or not fps > 0:
        raise DataError(f"{path}: field 'fps' must be a positive number ({_got(info, 'fps')})")
    feats = info.get("features")
    if not isinstance(feats, dict) or not feats:
        raise DataError(f"{path}: field 'features' must be a non-empty object ({_got(info, 'features')})")
    for k, ft in feats.items():
        if not isinstance(ft, dict):
            raise DataError(f"{path}: field 'features.{k}' must be an object (got {ft!r})")
        if not isinstance(ft.get("dtype"), str) or not ft["dtype"]:
            raise DataError(f"{path}: field 'features.{k}.dtype' must be a string ({_got(ft, 'dtype')})")
        shape = ft.get("shape")
        if not isinstance(shape, list | tuple) or not all(_is_int(d) and d > 0 for d in shape):
            raise DataError(
                f"{path}: field 'features.{k}.shape' must be a list of positive integers "
                f"({_got(ft, 'shape')})"
            )
    for key in ("total_episodes", "total_frames"):
        if not _is_int(info.get(key)) or info[key] < 0:
            raise DataError(f"{path}: field '{key}' must be a non-negative integer ({_got(info, key)})")
    if "total_tasks" in info and (not _is_int(info["total_tasks"]) or info["total_tasks"] < 0):
        raise DataError(
            f"{path}: field 'total_tasks' must be a non-negative integer ({_got(info, 'total_tasks')})"
        )
    if not isinstance(info.get("data_path", ""), str):
        raise DataError(f"{path}: field 'data_path' must be a string ({_got(info, 'data_path')})")


def _episode_rows(root: Path) -> int:
    """Episodes in ``meta/episodes``, from the parquet footers (no column is read)."""
    n = 0
    for f in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        try:
            n += pq.read_metadata(f).num_rows
        except (pa.ArrowException, OSError) as e:
            raise DataError(f"{f}: cannot read this parquet file ({e.__class__.__name__}: {e})") from e
    return n


def check_local_root(root: Path, info: dict) -> None:
    """``root``'s ``info.json`` (parsed as ``info``) and the files lerobot will read: any one
    missing makes lerobot fall back to the Hub, which a local root must never reach."""
    path = root / "meta" / "info.json"
    check_info(path, info)
    for rel, count, want in LAYOUT:
        if info.get(count, 0) > 0:
            p = root / rel
            present = p.is_file() if rel.endswith(".parquet") else next(p.rglob("*.parquet"), None)
            if not present:
                what = "missing" if not p.exists() else "has no parquet file"
                raise DataError(f"{p}: {what} (a LeRobot v3 dataset has {want})")
    n = _episode_rows(root)
    if n != info["total_episodes"]:
        raise DataError(
            f"{path}: field 'total_episodes' is {info['total_episodes']} but meta/episodes has {n} episodes"
        )


def _values_shape(value) -> list[int]:
    return list(np.shape(value)) or [1]


def _check_episode_ranges(root: Path, eps) -> None:
    """Episode ids are unique, and each episode's global frame range (``dataset_from_index`` /
    ``dataset_to_index``) is its ``length`` long and starts where the previous one ends: a subset's
    episodes are copied by these ranges, so one off by ten copies ten frames of its neighbour."""
    where = root / "meta" / "episodes"
    cols = [
        c
        for c in ("episode_index", "dataset_from_index", "dataset_to_index", "length")
        if c in eps.column_names
    ]
    df = eps.select_columns(cols).to_pandas()
    if "episode_index" in df and df["episode_index"].duplicated().any():
        dup = int(df.loc[df["episode_index"].duplicated(), "episode_index"].iloc[0])
        raise DataError(f"{where}: field 'episode_index': episode {dup} is listed twice")
    if not {"dataset_from_index", "dataset_to_index", "length"} <= set(df):
        return
    df = df.sort_values("dataset_from_index", kind="stable")
    lo, hi, n = (df[c].to_numpy(np.int64) for c in ("dataset_from_index", "dataset_to_index", "length"))
    ep = df["episode_index"].to_numpy() if "episode_index" in df else np.arange(len(df))
    empty = np.flatnonzero(n < 1)
    if len(empty):
        raise DataError(
            f"{where}: episode {int(ep[empty[0]])}: field 'length' is {n[empty[0]]} (an episode has frames)"
        )
    bad = np.flatnonzero(hi - lo != n)
    if len(bad):
        i = int(bad[0])
        raise DataError(
            f"{where}: episode {int(ep[i])}: fields 'dataset_from_index' {lo[i]} and 'dataset_to_index' "
            f"{hi[i]} span {hi[i] - lo[i]} frames, but its 'length' is {n[i]}"
        )
    gap = np.flatnonzero(lo[1:] != hi[:-1])
    if lo[0] != 0 or len(gap):
        i = 0 if lo[0] != 0 else int(gap[0]) + 1
        start = 0 if i == 0 else int(hi[i - 1])
        raise DataError(
            f"{where}: episode {int(ep[i])}: field 'dataset_from_index' is {lo[i]}, but the episodes "
            f"before it end at frame {start} (each episode's range starts where the previous one ends)"
        )


def _check_data_files(root: Path, meta) -> None:
    """The local data files hold ``total_frames`` rows (footers only) and every declared non-camera
    feature as a column: a declared feature no file holds would be copied into subsets as missing."""
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        return  # metadata only (see LAYOUT)
    feats = meta.features
    declared = [k for k, ft in feats.items() if ft.get("dtype") not in CAMERA_DTYPES]
    rows = 0
    for f in files:
        try:
            md = pq.read_metadata(f)
        except (pa.ArrowException, OSError) as e:
            raise DataError(f"{f}: cannot read this parquet file ({e.__class__.__name__}: {e})") from e
        rows += md.num_rows
        names = set(md.schema.to_arrow_schema().names)
        missing = [k for k in declared if k not in names]
        if missing:
            raise DataError(
                f"{f}: column '{missing[0]}' missing (meta/info.json declares feature '{missing[0]}')"
            )
    if rows != meta.total_frames:
        raise DataError(
            f"{root / 'meta' / 'info.json'}: field 'total_frames' is {meta.total_frames} but the data "
            f"files hold {rows} rows"
        )


def check_files(root: Path, meta) -> None:
    """What lerobot takes on trust: ``total_frames`` against the episode lengths, and each
    non-camera feature's declared shape against the first row of the first episode's data file
    (the file is read only where it is on disk: a Hub dataset may have metadata only)."""
    path = root / "meta" / "info.json"
    eps = meta.episodes
    if eps is None or len(eps) == 0:
        return
    if "length" in eps.column_names:
        frames = int(eps.select_columns(["length"]).to_pandas()["length"].sum())
        if frames != meta.total_frames:
            raise DataError(
                f"{path}: field 'total_frames' is {meta.total_frames} "
                f"but meta/episodes lengths sum to {frames}"
            )
    _check_episode_ranges(root, eps)
    _check_data_files(root, meta)
    if "data/chunk_index" in eps.column_names:
        c, f = eps[0]["data/chunk_index"], eps[0]["data/file_index"]
        data_file = root / meta.data_path.format(chunk_index=int(c), file_index=int(f))
    else:
        data_file = next(iter(sorted((root / "data").rglob("*.parquet"))), root / "data")
    if not data_file.is_file():  # metadata only (see LAYOUT): the readers name a missing file
        return
    feats = meta.features
    try:
        pf = pq.ParquetFile(data_file, memory_map=True)
        cols = [k for k in pf.schema_arrow.names if k in feats and feats[k]["dtype"] not in CAMERA_DTYPES]
        batch = next(pf.iter_batches(batch_size=1, columns=cols), None)
    except (pa.ArrowException, OSError) as e:
        raise DataError(f"{data_file}: cannot read this parquet file ({e.__class__.__name__}: {e})") from e
    if batch is None or batch.num_rows == 0:
        return
    for k in cols:
        value = batch.column(k)[0].as_py()
        declared = list(feats[k]["shape"])
        if value is not None and int(np.prod(_values_shape(value))) != int(np.prod(declared)):
            raise DataError(
                f"{path}: feature '{k}' has shape {declared} but {data_file} holds shape "
                f"{_values_shape(value)} per frame"
            )
