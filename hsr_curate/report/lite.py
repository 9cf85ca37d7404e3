"""A read-only view of a local LeRobot v3 dataset for the report: metadata, low-dim rows, camera frames.

Why not :func:`hsr_curate.data.open_dataset`: it goes through lerobot's ``LeRobotDatasetMetadata``,
and importing lerobot costs 3–6 s on a 2-core machine — more than building the whole page. The report
needs three things only — ``meta/info.json``, a few ``meta/episodes`` columns and chosen rows of the
data files — and reads them with pyarrow. Camera frames come from ``image`` features (PNG bytes in
the parquet, only the row groups that hold the wanted frames are read) or ``video`` features
(torchcodec, the decoder lerobot itself uses, at ``from_timestamp + frame / fps``).
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from hsr_curate.data.mapping import FeatureMapping, load_mapping
from hsr_curate.data.validate import check_info
from hsr_curate.errors import DataError


class LiteDataset:
    """``root`` of a LeRobot v3 dataset, opened without lerobot (see the module docstring)."""

    def __init__(self, root: str | Path, mapping: str | dict | FeatureMapping | None = None):
        self.root = Path(root)
        info_f = self.root / "meta" / "info.json"
        if not info_f.is_file():
            raise DataError(f"{self.root}: not a LeRobot dataset (meta/info.json missing)")
        try:
            self.info = json.loads(info_f.read_text())
        except json.JSONDecodeError as e:
            raise DataError(f"{info_f}: not valid JSON ({e.msg} at line {e.lineno})") from e
        check_info(info_f, self.info)  # the checks open_dataset makes, without importing lerobot
        if not isinstance(self.info.get("data_path"), str):
            raise DataError(f"{info_f}: field 'data_path' missing")
        self.features: dict[str, dict] = dict(self.info["features"])
        self.fps = int(self.info["fps"])
        self.mapping = load_mapping(mapping, self.features)

    # -- metadata ---------------------------------------------------------------------------------
    @cached_property
    def episodes(self) -> pd.DataFrame:
        """``episode_index``, ``task``, ``length``, ``from_index`` and the data/video file columns."""
        files = sorted((self.root / "meta" / "episodes").rglob("*.parquet"))
        if not files:
            raise DataError(f"{self.root}/meta/episodes: no parquet files")
        want = (
            "episode_index",
            "tasks",
            "length",
            "dataset_from_index",
            "data/chunk_index",
            "data/file_index",
        )
        names = pq.read_schema(files[0]).names
        cols = [c for c in names if c in want or (c.startswith("videos/") and not c.endswith("to_timestamp"))]
        for c in ("episode_index", "tasks", "length", "dataset_from_index"):
            if c not in names:
                raise DataError(f"{files[0]}: column '{c}' missing")
        df = pa.concat_tables([pq.read_table(f, columns=cols) for f in files]).to_pandas()
        df["task"] = df["tasks"].map(lambda t: str(t[0]) if t is not None and len(t) else "")
        df = df.rename(columns={"dataset_from_index": "from_index"}).drop(columns=["tasks"])
        return df.sort_values("episode_index").set_index("episode_index", drop=False).rename_axis(None)

    @property
    def num_frames(self) -> int:
        return int(self.info.get("total_frames") or self.episodes["length"].sum())

    def camera(self, key: str | None = None) -> str | None:
        """The camera feature to show: ``key``, else the mapping's first camera (None: no camera)."""
        cams = self.mapping.present_images(self.features)
        if key is not None:
            if key not in self.features or self.features[key].get("dtype") not in ("image", "video"):
                raise DataError(f"{self.root}/meta/info.json: --camera '{key}' is not a camera feature")
            return key
        return next(iter(cams.values()), None)

    def _keys(self, canonical: str) -> list[str]:
        keys = self.mapping.get(canonical) or ([canonical] if canonical in self.features else [])
        if not keys or any(k not in self.features for k in keys):
            raise DataError(f"{self.root}/meta/info.json: no feature for '{canonical}' ({self.mapping.name})")
        return keys

    def _files(self, episodes: Sequence[int]) -> list[Path]:
        eps = self.episodes.loc[list(episodes)]
        if "data/chunk_index" not in eps:
            return sorted((self.root / "data").rglob("*.parquet"))
        pairs = sorted(set(zip(eps["data/chunk_index"], eps["data/file_index"], strict=True)))
        return [
            self.root / self.info["data_path"].format(chunk_index=int(c), file_index=int(f)) for c, f in pairs
        ]

    # -- low-dim ----------------------------------------------------------------------------------
    def lowdim(
        self, names: Sequence[str], episodes: Sequence[int]
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(episode_index, frame_index, {canonical name: float32 [n, d]}) of ``episodes``' frames.

        Row groups whose ``episode_index`` statistics exclude every wanted episode are skipped.
        """
        keys = {n: self._keys(n) for n in names}
        episodes = sorted({int(e) for e in episodes})
        cols = list(dict.fromkeys(["episode_index", "frame_index", *(k for ks in keys.values() for k in ks)]))
        parts = [
            pq.read_table(f, columns=cols, filters=[("episode_index", "in", episodes)], memory_map=True)
            for f in self._files(episodes)
        ]
        t = pa.concat_tables(parts) if parts else None
        if t is None or t.num_rows == 0:
            empty = np.zeros(0, np.int64)
            return empty, empty, {n: np.zeros((0, 0), np.float32) for n in names}
        vals = {}
        for n, ks in keys.items():
            blocks = [
                np.asarray(t.column(k).combine_chunks().flatten(), np.float32).reshape(t.num_rows, -1)
                for k in ks
            ]
            vals[n] = np.concatenate(blocks, axis=1)
        return t.column("episode_index").to_numpy(), t.column("frame_index").to_numpy(), vals

    # -- camera frames ----------------------------------------------------------------------------
    def frames(self, key: str, picks: Sequence[tuple[int, int]]) -> list[np.ndarray]:
        """HxWx3 uint8 frames of camera ``key`` at (episode_index, frame_index) pairs, in order."""
        if not picks:
            return []
        if self.features[key].get("dtype") == "video":
            return self._video_frames(key, picks)
        return self._image_frames(key, picks)

    def _image_frames(self, key: str, picks: Sequence[tuple[int, int]]) -> list[np.ndarray]:
        from PIL import Image

        eps = self.episodes
        want = {int(eps.at[e, "from_index"]) + int(t): i for i, (e, t) in enumerate(picks)}
        out: list[np.ndarray | None] = [None] * len(picks)
        for f in self._files(sorted({e for e, _ in picks})):
            pf = pq.ParquetFile(f, memory_map=True)
            md = pf.metadata
            leaves = [md.schema.column(j).path for j in range(md.num_columns)]  # parquet leaf columns
            col = leaves.index("index")
            for g in range(md.num_row_groups):
                st = md.row_group(g).column(col).statistics
                if st is not None and st.has_min_max and not any(st.min <= i <= st.max for i in want):
                    continue  # this row group holds none of the wanted frames: its images stay unread
                t = pf.read_row_group(g, columns=["index", key])
                idx = t.column("index").to_numpy()
                cells = t.column(key)
                for r in np.flatnonzero(np.isin(idx, list(want))):
                    cell = cells[int(r)].as_py()
                    data = cell.get("bytes") if isinstance(cell, dict) else cell
                    if data is None and isinstance(cell, dict) and cell.get("path"):
                        data = (self.root / cell["path"]).read_bytes()
                    out[want[int(idx[r])]] = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
        missing = [picks[i] for i, v in enumerate(out) if v is None]
        if missing:
            raise DataError(f"{self.root}: frames {missing[:3]} of '{key}' not found in the data files")
        return out  # type: ignore[return-value]

    def _video_frames(self, key: str, picks: Sequence[tuple[int, int]]) -> list[np.ndarray]:
        try:
            from torchcodec.decoders import VideoDecoder
        except Exception as e:  # noqa: BLE001 - missing FFmpeg libraries raise RuntimeError, not ImportError
            raise DataError(f"{self.root}: cannot decode video feature '{key}' (torchcodec: {e})") from e
        eps = self.episodes
        pre = f"videos/{key}/"
        if f"{pre}from_timestamp" not in eps:
            raise DataError(f"{self.root}/meta/episodes: column '{pre}from_timestamp' missing")
        by_file: dict[Path, list[tuple[int, float]]] = {}
        for i, (e, t) in enumerate(picks):
            row = eps.loc[e]
            path = self.root / self.info["video_path"].format(
                video_key=key,
                chunk_index=int(row[f"{pre}chunk_index"]),
                file_index=int(row[f"{pre}file_index"]),
            )
            # a quarter frame past the frame's start: the frame shown then is this one, never its neighbour
            by_file.setdefault(path, []).append(
                (i, float(row[f"{pre}from_timestamp"]) + (t + 0.25) / self.fps)
            )
        out: list[np.ndarray | None] = [None] * len(picks)
        for path, items in by_file.items():
            if not path.is_file():
                raise DataError(f"{path}: video file missing (feature '{key}')")
            batch = VideoDecoder(str(path)).get_frames_played_at(seconds=[s for _, s in items])
            data = batch.data.permute(0, 2, 3, 1).numpy()  # NCHW -> NHWC
            for (i, _), img in zip(items, data, strict=True):
                out[i] = np.ascontiguousarray(img[..., :3])
        return out  # type: ignore[return-value]
