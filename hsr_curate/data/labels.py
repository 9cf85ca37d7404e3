"""Per-episode labels a curator filters on: instruction variants and the success flag.

In lerobot's DROID port both are per-frame columns that hold one value per episode
(``language_instruction``, ``_2``, ``_3`` as ``string``; ``is_episode_successful`` as ``bool``), so
they are read columnar with pyarrow from each episode's first row, string columns kept
dictionary-encoded, in bounded batches: no image is decoded and memory stays O(episodes + batch)
on a 27M-frame prior; the scan is cached per prior (see :func:`first_rows`). ``task`` (the LeRobot
task string) and ``meta/episodes`` columns come from the episode table without touching the data
files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from hsr_curate.data.mapping import INSTRUCTION_TASK
from hsr_curate.errors import DataError

BATCH_ROWS = 65_536


def episode_variants(episodes: pd.DataFrame) -> list[list[str]]:
    """Each episode's instruction variants: its ``variants`` column, else ``[task]``; empty ones dropped."""
    if "variants" in episodes:
        return [[str(v) for v in vs if str(v).strip()] for vs in episodes["variants"]]
    return [[t] if t.strip() else [] for t in episodes["task"].astype(str)]


@dataclass
class EpisodeLabels:
    """``table``: one row per episode — ``episode_index``, ``variants`` (the distinct non-empty
    instructions, in key order), ``success`` (True where the dataset has no flag)."""

    table: pd.DataFrame
    instruction_keys: list[str]
    success_key: str | None

    @property
    def instructed(self) -> np.ndarray:
        """Boolean per row: the episode has at least one instruction."""
        return self.table["variants"].map(len).to_numpy() > 0

    def counts(self) -> dict:
        """What every summary reports about the prior's labels."""
        n = len(self.table)
        instructed = self.instructed
        failed = ~self.table["success"].to_numpy(bool)
        return {
            "episodes": n,
            "without_instruction": int((~instructed).sum()),
            "failed": int(failed.sum()) if self.success_key else None,
            "instruction_keys": list(self.instruction_keys),
            "success_key": self.success_key,
            "distinct_instructions": int(len({v for vs in self.table["variants"] for v in vs})),
        }


def _decoded(table: pa.Table) -> pa.Table:
    """Dictionary-encoded columns as plain ones (only ever called on the few rows kept)."""
    cols = []
    for col in table.columns:
        if pa.types.is_dictionary(col.type):
            col = pa.chunked_array([c.dictionary_decode() for c in col.chunks], col.type.value_type)
        cols.append(col)
    return pa.table(cols, names=table.column_names)


def _row_group_chunks(md: pq.FileMetaData, batch_rows: int) -> list[list[int]]:
    """Consecutive row groups, at most ~``batch_rows`` rows per read (lerobot writes one row group
    per episode, so reading them one by one would cost a call per episode)."""
    chunks: list[list[int]] = [[]]
    rows = 0
    for i in range(md.num_row_groups):
        n = md.row_group(i).num_rows
        if chunks[-1] and rows + n > batch_rows:
            chunks.append([])
            rows = 0
        chunks[-1].append(i)
        rows += n
    return [c for c in chunks if c]


def _scan_first_rows(src, keys: list[str], batch_rows: int) -> pd.DataFrame:
    text = [k for k in keys if src.features.get(k, {}).get("dtype") in ("string", "str")]
    cols = ["episode_index", *keys]
    parts: list[pa.Table] = []
    last = None
    for f in src.data_files():
        pf = pq.ParquetFile(f, memory_map=True, read_dictionary=text)
        missing = [k for k in cols if k not in pf.schema_arrow.names]
        if missing:
            raise DataError(f"{f}: column '{missing[0]}' missing (declared in meta/info.json)")
        for groups in _row_group_chunks(pf.metadata, batch_rows):
            t = pf.read_row_groups(groups, columns=cols)
            ep = t.column("episode_index").combine_chunks()
            if len(ep) == 0:
                continue
            before = pa.array([-1 if last is None else last], ep.type)
            prev = pa.concat_arrays([before, ep.slice(0, len(ep) - 1)])
            starts = pc.indices_nonzero(pc.not_equal(ep, prev))
            last = ep[len(ep) - 1].as_py()
            parts.append(_decoded(t.take(starts)))
    if not parts:
        return pd.DataFrame(columns=cols)
    return pa.concat_tables(parts).to_pandas().drop_duplicates("episode_index")


def first_rows(src, keys: list[str], batch_rows: int = BATCH_ROWS) -> pd.DataFrame:
    """The value of every per-frame column in ``keys`` at each episode's first row, by episode_index.

    A scan touches every row group (DROID: ~92k, one per episode; tens of seconds on a busy 2-core
    machine, see ``benchmarks/droid_metadata.py``), so the result is cached under
    ``cache_root()/labels``, keyed by the data files' (path, size, mtime) and ``keys``: cluster,
    score and retrieve on the same prior scan it once.
    """
    from hsr_curate.cache import cache_root, file_fingerprint, stable_hash
    from hsr_curate.fsutil import atomic_file

    key = stable_hash("labels/v1", str(Path(src.root).resolve()), file_fingerprint(src.root / "data"), keys)
    cached = cache_root() / "labels" / f"{key}.parquet"
    if cached.is_file():
        df = pd.read_parquet(cached)
    else:
        df = _scan_first_rows(src, keys, batch_rows)
        with atomic_file(cached) as tmp:
            df.to_parquet(tmp, index=False)
    return df.set_index("episode_index")


def _as_flag(values: pd.Series, where: str) -> np.ndarray:
    """A success column as bool: bool as is, integers as ``!= 0``; anything else is an error."""
    v = values.to_numpy()
    if v.dtype == object:
        v = np.array([x[0] if isinstance(x, list | np.ndarray) and len(x) == 1 else x for x in v])
    if v.dtype == bool:
        return v
    if np.issubdtype(v.dtype, np.integer):
        return v != 0
    raise DataError(f"{where}: success flag has values of type {v.dtype}, expected bool")


def read_labels(src) -> EpisodeLabels:
    """Instruction variants and success flag of every episode of ``src`` (a :class:`Source`)."""
    eps = src.episodes
    where = f"{src.root}/meta/info.json"
    keys = src.mapping.instruction_keys(src.features, where)
    ep_cols = list(src.meta.episodes.column_names) if src.meta.episodes is not None else []
    success = src.mapping.success_key(src.features, ep_cols, where)
    frame_keys = [k for k in keys if k != INSTRUCTION_TASK]
    if success is not None and success in src.features:
        frame_keys.append(success)
    firsts = first_rows(src, frame_keys) if frame_keys else pd.DataFrame(index=eps["episode_index"])
    firsts = firsts.reindex(eps["episode_index"].to_numpy())
    columns = []
    for k in keys:
        col = eps["task"] if k == INSTRUCTION_TASK else firsts[k].reset_index(drop=True)
        columns.append(col.fillna("").astype(str).str.strip().tolist())
    variants = [list(dict.fromkeys(v for v in vs if v)) for vs in zip(*columns, strict=True)]
    task = eps["task"].astype(str).str.strip().tolist()
    # a dataset whose variant columns are all empty for an episode falls back to its task string
    variants = [vs or ([t] if t else []) for vs, t in zip(variants, task, strict=True)]
    if success is None:
        ok = np.ones(len(eps), bool)
    elif success in src.features:
        col = firsts[success]
        if col.isna().any():
            raise DataError(f"{src.root}/data: success flag '{success}' missing for some episodes")
        ok = _as_flag(col.reset_index(drop=True), f"{src.root}/data: '{success}'")
    else:
        meta = src.meta.episodes.select_columns(["episode_index", success]).to_pandas()
        col = meta.set_index("episode_index")[success].reindex(eps["episode_index"].to_numpy())
        ok = _as_flag(col.reset_index(drop=True), f"{src.root}/meta/episodes: '{success}'")
    table = pd.DataFrame(
        {"episode_index": eps["episode_index"].to_numpy(np.int64), "variants": variants, "success": ok}
    )
    return EpisodeLabels(table, keys, success)
