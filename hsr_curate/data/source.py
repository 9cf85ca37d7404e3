"""Open a LeRobot dataset (local root or Hub repo id) and read it the cheap way.

Metadata comes from lerobot's own :class:`LeRobotDatasetMetadata` (we never re-parse the format);
low-dimensional columns (state, action, indices) are read columnar from the parquet files with
pyarrow, memory-mapped, without decoding a single image or video frame — what clustering, scoring
and retrieval need on a 1.7 TB prior.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from hsr_curate.data.mapping import FeatureMapping, load_mapping
from hsr_curate.data.validate import check_files, check_local_root
from hsr_curate.errors import DataError

_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")
INDEX_COLUMNS = ("index", "episode_index", "frame_index", "timestamp", "task_index")


@dataclass(frozen=True, order=True)
class Segment:
    """A frame range inside one source episode: ``[from_frame, to_frame)``, episode-local."""

    episode_index: int
    from_frame: int
    to_frame: int

    @property
    def length(self) -> int:
        return self.to_frame - self.from_frame


@contextmanager
def parquet_errors(path) -> Iterator[None]:
    """Name the file when pyarrow cannot read it (truncated, not parquet, unreadable): a bare
    ``ArrowInvalid: Parquet magic bytes not found`` says nothing about which of 1,000 files."""
    try:
        yield
    except (pa.ArrowException, OSError) as e:
        raise DataError(f"{path}: cannot read this parquet file ({e.__class__.__name__}: {e})") from e


def _to_numpy(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """Fixed-size list / list columns → 2-D array; scalar columns → 1-D."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if (
        pa.types.is_fixed_size_list(arr.type)
        or pa.types.is_list(arr.type)
        or pa.types.is_large_list(arr.type)
    ):
        n = len(arr)
        values = np.asarray(arr.flatten().to_numpy(zero_copy_only=False))
        return values.reshape(n, -1) if n else values.reshape(0, 0)
    return np.asarray(arr.to_numpy(zero_copy_only=False))


def check_columns(table: pa.Table, keys: Sequence[str], path) -> None:
    """Each feature column of ``table`` (read from ``path``) has one width per frame and finite
    values: a ragged list column would reshape into shifted rows, and one NaN in a prior frame
    turns every behaviour-VAE score into NaN, both silently."""
    for k in keys:
        col = table.column(k)
        arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
        listed = pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type)
        if listed:
            lengths = pc.list_value_length(arr)
            lo, hi = pc.min(lengths).as_py(), pc.max(lengths).as_py()
            if lo != hi:
                raise DataError(
                    f"{path}: column '{k}' has rows of {lo} to {hi} values (a feature has one shape)"
                )
        flat = arr.flatten() if listed or pa.types.is_fixed_size_list(arr.type) else arr
        # in pyarrow, without a copy (the reader converts the column to numpy once, after this
        # check); a null reads as NaN there, so it counts as one
        if pa.types.is_floating(flat.type) and (
            flat.null_count > 0 or pc.all(pc.is_finite(flat)).as_py() is False
        ):
            values = _to_numpy(arr)
            row = int(np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))[0])
            at = ""
            if "episode_index" in table.column_names and "frame_index" in table.column_names:
                ep, fr = table.column("episode_index")[row].as_py(), table.column("frame_index")[row].as_py()
                at = f" (episode {ep}, frame {fr})"
            raise DataError(f"{path}: column '{k}' holds NaN or inf{at}")


@dataclass
class Source:
    """An opened LeRobot dataset plus the feature mapping the pipeline reads it through."""

    root: Path
    repo_id: str
    revision: str | None
    meta: object  # lerobot.datasets.dataset_metadata.LeRobotDatasetMetadata
    mapping: FeatureMapping = field(default_factory=lambda: load_mapping(None))

    # -- metadata ---------------------------------------------------------------------------------
    @property
    def fps(self) -> int:
        return int(self.meta.fps)

    @property
    def features(self) -> dict[str, dict]:
        return dict(self.meta.features)

    @property
    def info(self) -> dict:
        return dict(self.meta.info)

    @property
    def codebase_version(self) -> str:
        return str(self.meta.info.get("codebase_version", ""))

    @property
    def robot_type(self) -> str | None:
        return self.meta.robot_type

    @property
    def num_frames(self) -> int:
        return int(self.meta.total_frames)

    @property
    def num_episodes(self) -> int:
        return int(self.meta.total_episodes)

    @property
    def image_keys(self) -> list[str]:
        return [k for k, ft in self.features.items() if ft.get("dtype") in ("image", "video")]

    @property
    def video_keys(self) -> list[str]:
        return list(self.meta.video_keys)

    @cached_property
    def episodes(self) -> pd.DataFrame:
        """One row per episode, from ``meta/episodes`` only (O(episodes), no frame scan)."""
        eps = self.meta.episodes
        if eps is None or len(eps) == 0:
            raise DataError(f"{self.root}: dataset has no episodes (meta/episodes is empty)")
        cols = ["episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index"]
        cols += [c for c in ("data/chunk_index", "data/file_index") if c in eps.column_names]
        df = eps.select_columns(cols).to_pandas()
        df = df.rename(columns={"dataset_from_index": "from_index", "dataset_to_index": "to_index"})
        df["tasks"] = df["tasks"].map(lambda t: [str(x) for x in t] if t is not None else [])
        df["task"] = df["tasks"].map(lambda t: t[0] if t else "")
        df = df.sort_values("episode_index").reset_index(drop=True)
        front = ["episode_index", "task", "tasks", "length", "from_index", "to_index"]
        return df[front + [c for c in df.columns if c not in front]]

    @cached_property
    def labels(self):
        """Instruction variants and success flag per episode (:mod:`hsr_curate.data.labels`)."""
        from hsr_curate.data.labels import read_labels

        return read_labels(self)

    @property
    def tasks(self) -> list[str]:
        return [str(t) for t in self.meta.tasks.index]

    def extra_meta(self, name: str) -> dict | None:
        """A JSON sidecar in ``meta/`` (e.g. ``hsr_sim.json``, ``skills.json``) if present."""
        p = self.root / "meta" / name
        return json.loads(p.read_text()) if p.exists() else None

    # -- mapping ----------------------------------------------------------------------------------
    def keys(self, canonical: str) -> list[str]:
        keys = self.mapping.get(canonical)
        if not keys and canonical in self.features:
            keys = [canonical]
        if not keys:
            raise DataError(
                f"{self.root}: no feature mapped to '{canonical}' (mapping '{self.mapping.name}')"
            )
        for k in keys:
            if k not in self.features and k not in INDEX_COLUMNS:
                raise DataError(f"{self.root}: feature '{k}' (for '{canonical}') not in dataset")
        return keys

    def key(self, canonical: str) -> str:
        return self.keys(canonical)[0]

    def dim(self, canonical: str) -> int:
        return int(sum(int(np.prod(self.features[k]["shape"])) for k in self.keys(canonical)))

    # -- data -------------------------------------------------------------------------------------
    def data_files(self, episodes: Sequence[int] | None = None) -> list[Path]:
        """Parquet files holding ``episodes`` (all files when None)."""
        if episodes is not None and "data/chunk_index" in self.episodes.columns:
            sel = self.episodes[self.episodes["episode_index"].isin(list(episodes))]
            pairs = sorted(set(zip(sel["data/chunk_index"], sel["data/file_index"], strict=True)))
            return [
                self.root / self.meta.data_path.format(chunk_index=int(c), file_index=int(f))
                for c, f in pairs
            ]
        files = sorted((self.root / "data").rglob("*.parquet"))
        if not files:
            raise DataError(f"{self.root}/data: no parquet files")
        return files

    def _columns_for(self, names: Sequence[str]) -> tuple[list[str], dict[str, list[str]]]:
        wanted: dict[str, list[str]] = {}
        for n in names:
            wanted[n] = [n] if n in INDEX_COLUMNS else self.keys(n)
        cols = sorted({c for ks in wanted.values() for c in ks} | {"index", "episode_index", "frame_index"})
        for c in cols:
            if c in self.features and self.features[c].get("dtype") in ("image", "video"):
                raise DataError(f"{self.root}: '{c}' is a camera feature; read it with .lerobot()")
        return cols, wanted

    def _assemble(self, table: pa.Table, wanted: dict[str, list[str]]) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for name, ks in wanted.items():
            parts = [_to_numpy(table.column(k)) for k in ks]
            parts = [p.reshape(len(p), -1) if p.ndim == 1 and name not in INDEX_COLUMNS else p for p in parts]
            out[name] = np.concatenate(parts, axis=-1) if len(parts) > 1 else parts[0]
        for c in ("index", "episode_index", "frame_index"):
            out.setdefault(c, _to_numpy(table.column(c)).astype(np.int64))
        return out

    @cached_property
    def _episode_ids(self) -> np.ndarray:
        return np.sort(self.episodes["episode_index"].to_numpy(np.int64))

    def _check_episode_ids(self, table: pa.Table, path: Path) -> None:
        """Every row of ``table`` (from ``path``) belongs to an episode meta/episodes lists: rows of
        another would be read under no episode's range, or silently missed by a per-episode read."""
        if not table.num_rows:
            return
        ids = np.unique(_to_numpy(table.column("episode_index")).astype(np.int64))
        unknown = ids[~np.isin(ids, self._episode_ids)]
        if len(unknown):
            raise DataError(
                f"{path}: rows with episode_index {int(unknown[0])}, which meta/episodes does not list "
                "(data and metadata disagree)"
            )

    def read_lowdim(
        self, names: Sequence[str] = ("state", "action"), episodes: Sequence[int] | None = None
    ) -> dict[str, np.ndarray]:
        """Canonical low-dim features for ``episodes`` (all when None), frames in global order.

        Also returns ``index`` (global frame), ``episode_index`` and ``frame_index`` arrays.
        """
        cols, wanted = self._columns_for(names)
        features = [c for c in cols if c not in INDEX_COLUMNS]
        tables = []
        for f in self.data_files(episodes):
            with parquet_errors(f):
                t = pq.read_table(f, columns=cols, memory_map=True)
            if episodes is not None:
                t = t.filter(
                    pc.is_in(t.column("episode_index"), value_set=pa.array(list(episodes), pa.int64()))
                )
            check_columns(t, features, f)
            self._check_episode_ids(t, f)
            tables.append(t)
        table = pa.concat_tables(tables) if tables else pa.table({c: [] for c in cols})
        if episodes is not None:
            found = np.unique(_to_numpy(table.column("episode_index"))) if table.num_rows else []
            lost = sorted({int(e) for e in episodes} - {int(e) for e in found})
            if lost:  # meta/episodes names it, its data file holds none of its rows
                more = f" and {len(lost) - 1} more" if len(lost) > 1 else ""
                raise DataError(
                    f"{self.root}/data: no rows with episode_index {lost[0]}{more} (meta/episodes lists "
                    "them; data and metadata disagree)"
                )
        if table.num_rows:
            table = table.sort_by("index")
        return self._assemble(table, wanted)

    def iter_lowdim(
        self, names: Sequence[str] = ("state", "action"), batch_frames: int = 65536
    ) -> Iterator[dict[str, np.ndarray]]:
        """Stream low-dim features in batches of at most ``batch_frames`` (bounded memory)."""
        cols, wanted = self._columns_for(names)
        features = [c for c in cols if c not in INDEX_COLUMNS]
        for f in self.data_files():
            with parquet_errors(f):
                batches = pq.ParquetFile(f, memory_map=True).iter_batches(
                    batch_size=batch_frames, columns=cols
                )
            while True:
                with parquet_errors(f):
                    batch = next(batches, None)
                if batch is None:
                    break
                table = pa.Table.from_batches([batch])
                check_columns(table, features, f)
                self._check_episode_ids(table, f)
                yield self._assemble(table, wanted)

    def lerobot(self, episodes: Sequence[int] | None = None, **kwargs):
        """A ``LeRobotDataset`` over the same root (decodes images / video)."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        return LeRobotDataset(
            self.repo_id,
            root=self.root,
            revision=self.revision,
            episodes=list(episodes) if episodes is not None else None,
            **kwargs,
        )

    def describe(self) -> dict:
        """What ``hsr-curate info`` prints."""
        return {
            "root": str(self.root),
            "repo_id": self.repo_id,
            "revision": self.revision,
            "codebase_version": self.codebase_version,
            "robot_type": self.robot_type,
            "fps": self.fps,
            "episodes": self.num_episodes,
            "frames": self.num_frames,
            "tasks": int(self.meta.total_tasks),
            "features": {
                k: {"dtype": ft.get("dtype"), "shape": list(ft.get("shape") or [])}
                for k, ft in self.features.items()
            },
            "mapping": self.mapping.name,
        }


def _is_local_ref(ref: str) -> bool:
    return (
        ref.startswith(("/", "./", "../", "~")) or Path(ref).expanduser().exists() or not _REPO_ID.match(ref)
    )


def _unreadable_meta_file(root: Path) -> Path | None:
    """The first metadata parquet file whose footer cannot be read (to name it in the error)."""
    for f in sorted((root / "meta").rglob("*.parquet")):
        try:
            pq.read_metadata(f)
        except (pa.ArrowException, OSError):
            return f
    return None


def open_dataset(
    ref: str | Path,
    revision: str | None = None,
    mapping: str | dict | FeatureMapping | None = None,
    repo_id: str | None = None,
    instruction_keys: list[str] | None = None,
    success_key: str | None = None,
) -> Source:
    """Open a prior or target from a local root (offline) or a Hub repo id (+ revision).

    A local root is read without any network access, its metadata checked first
    (:mod:`hsr_curate.data.validate`). A repo id goes through lerobot's metadata
    loader, which downloads the metadata (and fails clearly offline). ``instruction_keys`` and
    ``success_key`` override the mapping's (``--instruction-keys``, ``--success-key``).
    """
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    ref_s = str(ref)
    if _is_local_ref(ref_s):
        root = Path(ref_s).expanduser()
        if not root.exists():
            raise DataError(f"{root}: dataset root does not exist")
        info_f = root / "meta" / "info.json"
        if not info_f.is_file():
            raise DataError(f"{root}: not a LeRobot dataset (meta/info.json missing)")
        try:
            info = json.loads(info_f.read_text())
        except (OSError, ValueError) as e:
            raise DataError(f"{info_f}: not valid JSON ({e.__class__.__name__}: {e})") from e
        check_local_root(root, info)
        rid = repo_id or f"local/{root.resolve().name}"
        try:
            meta = LeRobotDatasetMetadata(rid, root=root, revision=revision)
        except Exception as e:  # noqa: BLE001 - surface lerobot's reason on one line
            where = _unreadable_meta_file(root) or root
            raise DataError(f"{where}: cannot read LeRobot metadata ({e.__class__.__name__}: {e})") from e
    else:
        rid = ref_s
        try:
            meta = LeRobotDatasetMetadata(rid, revision=revision)
        except Exception as e:  # noqa: BLE001
            raise DataError(
                f"{rid}: no such directory; as a Hub id: cannot open dataset '{rid}' "
                f"(revision {revision or 'main'}): {e.__class__.__name__}: {e}"
            ) from e
        root = Path(meta.root)
    check_files(root, meta)
    m = load_mapping(mapping, meta.features).with_overrides(instruction_keys, success_key)
    src = Source(root=root, repo_id=rid, revision=revision, meta=meta, mapping=m)
    return src
