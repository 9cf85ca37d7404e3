"""Write new LeRobot v3 datasets: episode subsets, frame-range subsets, and merges.

Every writer is a function from opened datasets to a *new* dataset written elsewhere, like
lerobot's ``dataset_tools``; nothing is modified in place and the output appears atomically. All
three share one engine: a list of (source, :class:`Segment`) pieces, each becoming one new episode.
Rows move columnar with pyarrow (image bytes copied, not re-encoded), video files are linked and
addressed by timestamps (see :mod:`writer_video`), and the metadata goes through lerobot's own
``LeRobotDatasetMetadata`` / ``io_utils`` writers so the output is whatever lerobot itself writes.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from hsr_curate.console import track
from hsr_curate.data.source import Segment, Source, parquet_errors
from hsr_curate.data.writer_meta import EpisodeMetaWriter, stats_columns
from hsr_curate.data.writer_rows import RowReader, ShardWriter, ranks, rebase
from hsr_curate.data.writer_stats import (
    aggregate,
    batch_stats,
    concat,
    image_sample_sizes,
    lerobot_sample_count,
    source_episode_stats,
)
from hsr_curate.data.writer_video import VideoLinker, episode_video_columns
from hsr_curate.errors import DataError
from hsr_curate.fsutil import atomic_dir, check_writable

_LEROBOT_META = {"info.json", "stats.json", "tasks.parquet", "episodes"}
MergeInput = Sequence[Source] | Sequence[tuple[Source, Sequence[Segment] | None]]


def _episode_rows(src: Source) -> pd.DataFrame:
    """meta/episodes without the stats columns, indexed by episode_index."""
    eps = src.meta.episodes
    if eps is None or len(eps) == 0:
        raise DataError(f"{src.root}: dataset has no episodes (meta/episodes is empty)")
    cols = [c for c in eps.column_names if not c.startswith("stats/")]
    return eps.select_columns(cols).to_pandas().set_index("episode_index", drop=False)


def _check_pieces(src: Source, rows: pd.DataFrame, segments: Sequence[Segment]) -> None:
    if not segments:
        return
    ep = np.array([s.episode_index for s in segments], dtype=np.int64)
    a = np.array([s.from_frame for s in segments], dtype=np.int64)
    b = np.array([s.to_frame for s in segments], dtype=np.int64)
    known = np.isin(ep, rows.index.to_numpy())
    if not known.all():
        e = int(ep[~known][0])
        raise DataError(f"{src.root}: episode {e} not in dataset ({len(rows)} episodes)")
    length = rows["length"].reindex(ep).to_numpy(np.int64)
    bad = np.flatnonzero(~((a >= 0) & (a < b) & (b <= length)))
    if len(bad):
        i = int(bad[0])
        raise DataError(
            f"{src.root}: segment frames [{a[i]}, {b[i]}) outside episode "
            f"{ep[i]} (length {length[i]}) or empty"
        )


def check_mergeable(sources: Sequence[Source]) -> None:
    """Datasets can be merged into one output only with the same fps and features (names, dtypes,
    shapes); stricter than :func:`hsr_curate.data.compat.check_comparable` (dims and fps only)."""
    a = sources[0]
    for b in sources[1:]:
        where = f"cannot merge {a.root} and {b.root}"
        if a.fps != b.fps:
            raise DataError(f"{where}: fps differ ({a.fps} vs {b.fps})")
        fa, fb = a.features, b.features
        for key in sorted(set(fa) ^ set(fb)):
            raise DataError(f"{where}: feature '{key}' only in {a.root if key in fa else b.root}")
        for key in fa:
            for field in ("dtype", "shape"):
                va, vb = fa[key].get(field), fb[key].get(field)
                if field == "shape":
                    va, vb = tuple(va or ()), tuple(vb or ())
                if va != vb:
                    raise DataError(f"{where}: feature '{key}' {field} differs ({va} vs {vb})")


def _check_extra_meta(extra_meta: dict | None) -> dict[str, str]:
    """name -> JSON text, validated before any writing starts."""
    out: dict[str, str] = {}
    for name, obj in (extra_meta or {}).items():
        fname = name if name.endswith(".json") else f"{name}.json"
        if "/" in fname or "\\" in fname or fname.startswith(".") or fname in _LEROBOT_META:
            raise DataError(f"extra_meta: '{name}' is not a free file name in meta/")
        try:
            out[fname] = json.dumps(obj, indent=2, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise DataError(f"extra_meta: '{name}' is not JSON-serialisable ({e})") from e
    return out


def _first_appearance(values: np.ndarray) -> np.ndarray:
    uniq, first = np.unique(values, return_index=True)
    return uniq[np.argsort(first)]


class _Tasks:
    """New task table, built in order of first appearance; per-source old->new index maps."""

    def __init__(self, sources: Sequence[Source]) -> None:
        self.names: dict[str, int] = {}
        self.roots = [s.root for s in sources]
        self.src_names = [[str(t) for t in s.meta.tasks.index] for s in sources]
        self.src_index = [s.meta.tasks["task_index"].to_numpy() for s in sources]
        self.maps = [
            np.full(int(ix.max()) + 1 if len(ix) else 0, -1, dtype=np.int64) for ix in self.src_index
        ]

    def batch(
        self, source: np.ndarray, lengths: np.ndarray, old: np.ndarray
    ) -> tuple[list[list[str]], np.ndarray]:
        """Register the tasks of consecutive segments (``source[i]`` each, rows ``old`` task
        indices); returns each segment's task strings (first appearance) and every row's new index."""
        seg = np.repeat(np.arange(len(lengths)), lengths)
        src = np.repeat(source, lengths)
        for si in np.unique(source).tolist():
            bad = old[(src == si) & ~np.isin(old, self.src_index[si])]
            if len(bad):
                raise DataError(
                    f"{self.roots[si]}/meta/tasks.parquet: no task with task_index {int(bad[0])} (field "
                    "'task_index' of frames in data/)"
                )
        width = max(len(m) for m in self.maps) + 1
        for k in _first_appearance(src * width + old):  # register in order of first appearance
            si, t = divmod(int(k), width)
            m, names, index = self.maps[si], self.src_names[si], self.src_index[si]
            if m[t] < 0:
                name = names[int(np.nonzero(index == t)[0][0])]
                m[t] = self.names.setdefault(name, len(self.names))
        new = np.empty(len(old), dtype=np.int64)
        for si in np.unique(source).tolist():
            rows = src == si
            new[rows] = self.maps[si][old[rows]]
        pairs = _first_appearance(seg * (len(self.names) + 1) + new)
        per: list[list[str]] = [[] for _ in lengths]
        inv = {i: n for n, i in self.names.items()}
        for k in pairs.tolist():
            s, t = divmod(k, len(self.names) + 1)
            per[s].append(inv[t])
        return per, new

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(
            {"task_index": list(self.names.values())}, index=pd.Index(list(self.names), name="task")
        )


#: frames per batch written at once (bounded further by bytes: ``_BATCH_BYTES`` of input rows)
_BATCH_FRAMES = 65_536
_BATCH_BYTES = 64 * 1024**2


def _bytes_per_frame(src: Source) -> float:
    """Uncompressed bytes of one row of ``src`` (from the first data file's footer)."""
    md = pq.read_metadata(src.data_files()[0])
    rows = max(1, md.num_rows)
    return sum(md.row_group(i).total_byte_size for i in range(md.num_row_groups)) / rows


def _batches(lengths: np.ndarray, max_frames: int) -> list[tuple[int, int]]:
    """[a, b) piece ranges of at most ``max_frames`` frames each (a longer piece goes alone)."""
    out, a, frames = [], 0, 0
    for i, n in enumerate(lengths.tolist()):
        if i > a and frames + n > max_frames:
            out.append((a, i))
            a, frames = i, 0
        frames += n
    if len(lengths):
        out.append((a, len(lengths)))
    return out


class _Plan:
    """Every piece as arrays: source, episode, data file (id), global start, length, whole."""

    def __init__(self, sources: Sequence[Source], rows: list[pd.DataFrame], pieces) -> None:
        self.rows = rows
        self.source = np.array([si for si, _ in pieces], dtype=np.int64)
        self.episode = np.array([seg.episode_index for _, seg in pieces], dtype=np.int64)
        self.length = np.array([seg.length for _, seg in pieces], dtype=np.int64)
        offset = np.array([seg.from_frame for _, seg in pieces], dtype=np.int64)
        n = len(pieces)
        self.start, self.whole = np.zeros(n, np.int64), np.zeros(n, bool)
        self.file = np.zeros(n, np.int64)  # index into self.paths
        self.paths: list[Path] = []
        for si, src in enumerate(sources):
            mine = np.flatnonzero(self.source == si)
            if not len(mine):
                continue
            r = rows[si].loc[self.episode[mine]]
            self.start[mine] = r["dataset_from_index"].to_numpy(np.int64) + offset[mine]
            self.whole[mine] = (offset[mine] == 0) & (self.length[mine] == r["length"].to_numpy(np.int64))
            pairs = np.stack(
                [r["data/chunk_index"].to_numpy(np.int64), r["data/file_index"].to_numpy(np.int64)], axis=1
            )
            uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
            self.file[mine] = len(self.paths) + inv.reshape(-1)
            for c, f in uniq.tolist():
                self.paths.append(src.root / src.meta.data_path.format(chunk_index=c, file_index=f))

    def source_row(self, i: int) -> dict:
        return self.rows[int(self.source[i])].loc[int(self.episode[i])].to_dict()


def _read_batch(readers: list[RowReader], plan: _Plan, a: int, b: int) -> pa.Table:
    """The rows of pieces ``a..b-1`` in order, with one ``take``: pieces may come in any order,
    so the row groups they touch are read file by file and the rows picked in piece order."""
    files, mine = plan.file[a:b], plan.length[a:b]
    out_start = np.cumsum(mine) - mine  # where each piece's rows go in the batch
    rows = np.empty(int(mine.sum()), dtype=np.int64)
    tables, offset = [], 0
    for f in np.unique(files).tolist():
        idx = np.flatnonzero(files == f)
        st, lengths = plan.start[idx + a], mine[idx]
        table, pos = readers[plan.source[idx[0] + a]].locate(plan.paths[f], st, st + lengths)
        rows[np.repeat(out_start[idx], lengths) + ranks(lengths)] = offset + pos
        tables.append(table)
        offset += table.num_rows
    table = pa.concat_tables(tables) if len(tables) > 1 else tables[0]
    return table.take(pa.array(rows))


def _write(
    items: Sequence[tuple[Source, Sequence[Segment]]],
    out: str | Path,
    overwrite: bool,
    repo_id: str | None,
    extra_meta: dict | None,
) -> Path:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.io_utils import write_info, write_stats, write_tasks

    out = Path(out)
    sources = [s for s, _ in items]
    pieces = [(i, seg) for i, (_, segs) in enumerate(items) for seg in segs]
    if not pieces:
        raise DataError(f"{out}: empty selection (no episodes or segments to write)")
    check_writable(out, overwrite)
    extra = _check_extra_meta(extra_meta)
    check_mergeable(sources)
    rows = [_episode_rows(s) for s in sources]
    for (src, segs), r in zip(items, rows, strict=True):
        _check_pieces(src, r, segs)
    base = sources[0]
    features, video_keys = base.features, list(base.meta.video_keys)
    with parquet_errors(base.data_files()[0]):
        schema = pq.read_schema(base.data_files()[0])
        per_frame = max(_bytes_per_frame(s) for s in sources)
    tasks = _Tasks(sources)
    readers = [RowReader(s.root) for s in sources]
    repo_id = repo_id or f"local/{out.name}"
    plan = _Plan(sources, rows, pieces)
    # source stats are reused for whole episodes (and for video features): read only those
    reuse_all = any(
        ft.get("dtype") == "video" or (ft.get("info") or {}).get("is_depth_map") for ft in features.values()
    )
    src_stats = [
        source_episode_stats(s, set(plan.episode[(plan.source == si) & (plan.whole | reuse_all)].tolist()))
        for si, s in enumerate(sources)
    ]
    piece_stats = [src_stats[si].get(int(e), {}) for si, e in zip(plan.source, plan.episode, strict=True)]
    image_sizes = np.zeros(len(pieces), dtype=np.int64)  # frames decoded per piece for image stats
    if any(ft.get("dtype") == "image" for ft in features.values()):
        image_sizes[~plan.whole] = image_sample_sizes(plan.length[~plan.whole])
        image_sizes[plan.whole] = lerobot_sample_count(plan.length[plan.whole])
    batches = _batches(plan.length, max(1, min(_BATCH_FRAMES, int(_BATCH_BYTES / max(per_frame, 1.0)))))

    with atomic_dir(out, overwrite) as tmp:
        tmp.rmdir()  # lerobot's create() insists on making the root itself
        meta = LeRobotDatasetMetadata.create(
            repo_id=repo_id,
            fps=base.fps,
            features=features,
            robot_type=base.robot_type,
            root=tmp,
            use_videos=bool(video_keys),
            chunks_size=base.meta.chunks_size,
            data_files_size_in_mb=base.meta.data_files_size_in_mb,
            video_files_size_in_mb=base.meta.video_files_size_in_mb,
        )
        shards = ShardWriter(tmp, meta.data_path, schema, meta.data_files_size_in_mb, meta.chunks_size)
        episodes = EpisodeMetaWriter(tmp, meta.data_files_size_in_mb, meta.chunks_size)
        linker = VideoLinker(tmp, meta.video_path, meta.chunks_size) if video_keys else None
        all_stats, first = [], 0
        try:
            for a, b in track(batches, f"writing {out.name}", total=len(batches)):
                table = _read_batch(readers, plan, a, b)
                lengths = plan.length[a:b]
                ep_tasks, task_index = tasks.batch(
                    plan.source[a:b], lengths, table.column("task_index").to_numpy()
                )
                new_eps = np.arange(a, b)
                table, ts0 = rebase(table, schema, lengths, new_eps, first, task_index)
                chunk, file = shards.write(table)
                stats = batch_stats(
                    table, features, lengths, piece_stats[a:b], plan.whole[a:b], image_sizes[a:b]
                )
                ends = first + np.cumsum(lengths)
                cols: dict = {
                    "episode_index": new_eps,
                    "tasks": pa.array(ep_tasks, pa.list_(pa.string())),
                    "length": lengths,
                    "data/chunk_index": np.full(b - a, chunk, np.int64),
                    "data/file_index": np.full(b - a, file, np.int64),
                    "dataset_from_index": ends - lengths,
                    "dataset_to_index": ends,
                }
                if linker is not None:
                    video = [
                        episode_video_columns(
                            linker, int(plan.source[i]), sources[plan.source[i]].root,
                            sources[plan.source[i]].meta.video_path, video_keys, plan.source_row(i),
                            float(ts0[i - a]), int(plan.length[i]), base.fps, bool(plan.whole[i]),
                        )
                        for i in range(a, b)
                    ]  # fmt: skip
                    cols.update({k: [v[k] for v in video] for k in video[0]})
                cols.update(stats_columns(stats, list(features)))
                episodes.write(cols)
                all_stats.append(stats)
                first = int(ends[-1])
        finally:
            shards.close()
            episodes.close()
            meta.finalize()
        meta.tasks = tasks.frame()
        write_tasks(meta.tasks, tmp)
        meta.info.total_episodes = len(pieces)
        meta.info.total_frames = first
        meta.info.total_tasks = len(meta.tasks)
        meta.info.splits = {"train": f"0:{len(pieces)}"}
        write_info(meta.info, tmp)
        write_stats({k: v for k, v in aggregate(concat(all_stats)).items() if k in features}, tmp)
        for fname, text in extra.items():
            (tmp / "meta" / fname).write_text(text)
    return out


def write_episodes(
    src: Source,
    episodes: Iterable[int],
    out: str | Path,
    overwrite: bool = False,
    repo_id: str | None = None,
    extra_meta: dict | None = None,
) -> Path:
    """A new dataset holding whole ``episodes`` of ``src`` (in the given order, renumbered 0..n-1)."""
    rows = _episode_rows(src)
    eps = [int(e) for e in episodes]
    missing = [e for e in eps if e not in rows.index]
    if missing:
        raise DataError(f"{src.root}: episodes {missing[:10]} not in dataset ({len(rows)} episodes)")
    segs = [Segment(e, 0, int(rows.at[e, "length"])) for e in eps]
    return _write([(src, segs)], out, overwrite, repo_id, extra_meta)


def write_segments(
    src: Source,
    segments: Sequence[Segment],
    out: str | Path,
    overwrite: bool = False,
    repo_id: str | None = None,
    extra_meta: dict | None = None,
) -> Path:
    """A new dataset where each frame range ``segments[i]`` of ``src`` is episode ``i``.

    Frames are renumbered (``frame_index``/``timestamp`` from 0, global ``index`` contiguous),
    task strings are kept and ``task_index`` remapped to the tasks present.
    """
    return _write([(src, list(segments))], out, overwrite, repo_id, extra_meta)


def merge_datasets(
    sources: MergeInput,
    out: str | Path,
    overwrite: bool = False,
    repo_id: str | None = None,
    extra_meta: dict | None = None,
) -> Path:
    """One dataset from several: each item a Source (all episodes) or (Source, segments | None).

    The sources must have the same fps and features (names, dtypes, shapes); the first one's
    robot_type and video encoding info are kept. Episodes are numbered in input order.
    """
    items: list[tuple[Source, list[Segment]]] = []
    for item in sources:
        src, segs = (item, None) if isinstance(item, Source) else item
        if segs is None:
            rows = _episode_rows(src)
            segs = [Segment(int(e), 0, int(n)) for e, n in zip(rows.index, rows["length"], strict=True)]
        items.append((src, list(segs)))
    if not items:
        raise DataError(f"{out}: nothing to merge (no sources)")
    return _write(items, out, overwrite, repo_id, extra_meta)
