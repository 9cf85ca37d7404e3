"""Training frames in memory: decode every image once, then batches are pure tensor indexing.

Why: a per-sample ``LeRobotDataset.__getitem__`` decodes PNG/video in the hot loop and caps a
2-core machine at a few hundred samples/s. The datasets the bundled policy trains on are small
(64x64 cameras, <=100k frames = 2.5 GB uint8), so we read the low-dim columns with pyarrow,
decode each camera column once into a uint8 ``[N, cams, 3, H, W]`` tensor and build action
chunks by index arithmetic at batch time.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow.parquet as pq

from hsr_curate.data import Source
from hsr_curate.data.source import parquet_errors
from hsr_curate.errors import DataError


@dataclass
class FrameData:
    """All frames of one or more datasets, ready to batch.

    ``ep_end[i]`` is the global (exclusive) end of frame ``i``'s episode, so the chunk of future
    actions for frame ``i`` is ``actions[i : min(i + chunk, ep_end[i])]`` plus padding.
    """

    images: np.ndarray  # uint8 [N, cams, 3, H, W] (cams may be 0)
    state: np.ndarray  # float32 [N, ds]
    action: np.ndarray  # float32 [N, da]
    task_index: np.ndarray  # int64 [N] into ``tasks``
    tasks: list[str]
    episode: np.ndarray  # int64 [N] episode id (unique within this FrameData)
    ep_end: np.ndarray  # int64 [N]
    cameras: list[str]  # canonical camera names, e.g. ["images.image", "images.wrist_image"]

    def __len__(self) -> int:
        return len(self.state)

    @property
    def num_episodes(self) -> int:
        return len(np.unique(self.episode))

    def select_episodes(self, episodes: Sequence[int]) -> FrameData:
        """The frames of ``episodes`` (ids as in ``self.episode``), episode ends re-based."""
        mask = np.isin(self.episode, np.asarray(list(episodes), dtype=np.int64))
        idx = np.flatnonzero(mask)
        return _from_parts(
            self.images[idx],
            self.state[idx],
            self.action[idx],
            self.task_index[idx],
            self.tasks,
            self.episode[idx],
            self.cameras,
        )


def _episode_ends(episode: np.ndarray) -> np.ndarray:
    """Exclusive end index of each frame's (contiguous) episode run."""
    n = len(episode)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    change = np.flatnonzero(np.diff(episode)) + 1
    ends = np.append(change, n)
    starts = np.insert(change, 0, 0)
    out = np.empty(n, dtype=np.int64)
    for s, e in zip(starts, ends, strict=True):
        out[s:e] = e
    return out


def _from_parts(images, state, action, task_index, tasks, episode, cameras) -> FrameData:
    return FrameData(
        images=images,
        state=state,
        action=action,
        task_index=task_index,
        tasks=list(tasks),
        episode=episode,
        ep_end=_episode_ends(episode),
        cameras=list(cameras),
    )


def _decode_png_column(col, size: int) -> np.ndarray:
    from PIL import Image

    structs = col.combine_chunks()
    blobs = structs.field("bytes").to_pylist()
    out = np.empty((len(blobs), 3, size, size), dtype=np.uint8)
    for i, b in enumerate(blobs):
        if b is None:
            raise DataError("image cell without bytes (images stored as external paths are not supported)")
        im = Image.open(io.BytesIO(b)).convert("RGB")
        if im.size != (size, size):
            im = im.resize((size, size), Image.BILINEAR)
        out[i] = np.asarray(im).transpose(2, 0, 1)
    return out


def _decode_video(src: Source, key: str, episodes: np.ndarray, frames: np.ndarray, size: int) -> np.ndarray:
    import torch
    from lerobot.datasets.video_utils import decode_video_frames

    eps = src.meta.episodes.to_pandas().set_index("episode_index")
    out = np.empty((len(frames), 3, size, size), dtype=np.uint8)
    for ep in np.unique(episodes):
        rows = np.flatnonzero(episodes == ep)
        t0 = float(eps.loc[int(ep), f"videos/{key}/from_timestamp"])
        ts = [t0 + float(f) / src.fps for f in frames[rows]]
        path = src.root / src.meta.get_video_file_path(int(ep), key)
        vid = decode_video_frames(path, ts, tolerance_s=0.5 / src.fps, return_uint8=True)
        if vid.shape[-1] != size or vid.shape[-2] != size:
            vid = torch.nn.functional.interpolate(vid.float(), size=(size, size), mode="bilinear")
            vid = vid.round().clamp(0, 255).to(torch.uint8)
        out[rows] = vid.numpy()
    return out


def load_frames(
    src: Source,
    episodes: Sequence[int] | None = None,
    image_size: int = 64,
    cameras: Sequence[str] | None = None,
    use_images: bool = True,
    state_names: Sequence[str] = ("state",),
) -> FrameData:
    """Read ``episodes`` of ``src`` (all when None) into memory.

    ``cameras`` are canonical names (``images.image``); None means every camera the mapping finds.
    ``state_names`` are concatenated into ``state`` (the lowdim policy: ``state`` and
    ``environment_state``). Episode ids in the result are the source's ``episode_index``.
    """
    low = src.read_lowdim([*state_names, "action"], episodes=episodes)
    if len(state_names) > 1:
        low["state"] = np.concatenate([low[n].reshape(len(low[n]), -1) for n in state_names], axis=1)
    n = len(low["index"])
    if n == 0:
        raise DataError(f"{src.root}: no frames for the requested episodes")
    task_col = _read_column(src, "task_index", episodes, low["index"])
    task_names = _task_names(src)
    known = np.asarray([bool(t) for t in task_names] + [False])  # index len(names): out of range
    unknown = ~known[np.minimum(task_col.astype(np.int64), len(task_names))]
    if unknown.any():  # a frame would train under the instruction "" (or index past the table)
        i = int(np.flatnonzero(unknown)[0])
        raise DataError(
            f"{src.root}/meta/tasks.parquet: no task with task_index {int(task_col[i])} (field 'task_index' "
            f"of episode {int(low['episode_index'][i])}'s frames in data/)"
        )
    if cameras is None:
        cameras = sorted(src.mapping.present_images(src.features)) if use_images else []
    images = np.zeros((n, len(cameras), 3, image_size, image_size), dtype=np.uint8)
    for ci, cam in enumerate(cameras if use_images else []):
        key = src.key(cam)
        dtype = src.features[key].get("dtype")
        if dtype == "image":
            images[:, ci] = _read_images(src, key, episodes, low["index"], image_size)
        elif dtype == "video":
            images[:, ci] = _decode_video(src, key, low["episode_index"], low["frame_index"], image_size)
        else:
            raise DataError(f"{src.root}/meta/info.json: feature '{key}' is not an image or video")
    if not use_images:
        images = images[:, :0]
        cameras = []
    return _from_parts(
        images,
        low["state"].astype(np.float32),
        low["action"].astype(np.float32),
        task_col.astype(np.int64),
        task_names,
        low["episode_index"].astype(np.int64),
        cameras,
    )


def load_segments(src: Source, segments, **kw) -> FrameData:
    """Frame ranges of ``src`` (rows with ``episode_index``, ``from_frame``, ``to_frame``), each
    range its own episode — what ``write_segments`` would have written, without the copy.

    This is how training reads a ``retrieve --no-copy`` output: the manifest's rows straight from
    the prior. ``kw`` as for :func:`load_frames`.
    """
    ep = np.asarray(segments["episode_index"], dtype=np.int64)
    lo = np.asarray(segments["from_frame"], dtype=np.int64)
    hi = np.asarray(segments["to_frame"], dtype=np.int64)
    if len(ep) == 0:
        raise DataError(f"{src.root}: no segments to load")
    full = load_frames(src, episodes=sorted(set(ep.tolist())), **kw)
    ids, starts, counts = np.unique(full.episode, return_index=True, return_counts=True)
    pos = np.searchsorted(ids, ep)
    if (ids[np.minimum(pos, len(ids) - 1)] != ep).any() or (hi > counts[np.minimum(pos, len(ids) - 1)]).any():
        raise DataError(f"{src.root}: a manifest segment lies outside its episode (prior changed?)")
    idx = np.concatenate([starts[p] + np.arange(a, b) for p, a, b in zip(pos, lo, hi, strict=True)])
    seg_id = np.repeat(np.arange(len(ep), dtype=np.int64), hi - lo)
    return _from_parts(
        full.images[idx],
        full.state[idx],
        full.action[idx],
        full.task_index[idx],
        full.tasks,
        seg_id,
        full.cameras,
    )


def _task_names(src: Source) -> list[str]:
    """Task strings indexed by ``task_index`` (the tasks table's row order is not guaranteed)."""
    t = src.meta.tasks
    names = [""] * (int(t["task_index"].max()) + 1 if len(t) else 0)
    for name, ti in zip(t.index, t["task_index"], strict=True):
        names[int(ti)] = str(name)
    return names


def _filtered_tables(src: Source, columns: list[str], episodes: Sequence[int] | None):
    import pyarrow as pa
    import pyarrow.compute as pc

    for f in src.data_files(episodes):
        with parquet_errors(f):
            t = pq.read_table(f, columns=columns, memory_map=True)
        if episodes is not None:
            t = t.filter(pc.is_in(t.column("episode_index"), value_set=pa.array(list(episodes), pa.int64())))
        yield t


def _order(t_index: np.ndarray, want_index: np.ndarray) -> np.ndarray:
    """Positions in ``t_index`` of each of ``want_index`` (both global frame indices)."""
    pos = np.argsort(t_index, kind="stable")
    found = pos[np.searchsorted(t_index[pos], want_index)]
    if not np.array_equal(t_index[found], want_index):
        raise DataError("frame index mismatch between parquet reads (dataset changed while reading?)")
    return found


def _read_column(src: Source, col: str, episodes, want_index: np.ndarray) -> np.ndarray:
    import pyarrow as pa

    t = pa.concat_tables(list(_filtered_tables(src, ["index", "episode_index", col], episodes)))
    idx = t.column("index").to_numpy()
    return t.column(col).to_numpy()[_order(idx, want_index)]


def _read_images(src: Source, key: str, episodes, want_index: np.ndarray, size: int) -> np.ndarray:
    parts, idx = [], []
    for t in _filtered_tables(src, ["index", "episode_index", key], episodes):
        parts.append(_decode_png_column(t.column(key), size))
        idx.append(t.column("index").to_numpy())
    arr, all_idx = np.concatenate(parts), np.concatenate(idx)
    return arr[_order(all_idx, want_index)]


def concat_frames(parts: Sequence[FrameData]) -> FrameData:
    """One FrameData from several (tasks merged by string, episode ids made unique)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        raise DataError("no training frames")
    cams = parts[0].cameras
    for p in parts[1:]:
        if (
            p.cameras != cams
            or p.state.shape[1] != parts[0].state.shape[1]
            or (p.action.shape[1] != parts[0].action.shape[1])
        ):
            raise DataError("datasets to combine differ in cameras or state/action dimensions")
    tasks: list[str] = []
    lookup: dict[str, int] = {}
    task_idx, episodes, offset = [], [], 0
    for p in parts:
        remap = np.array([lookup.setdefault(t, len(lookup)) for t in p.tasks], dtype=np.int64)
        task_idx.append(remap[p.task_index] if len(remap) else p.task_index)
        _, ep_local = np.unique(p.episode, return_inverse=True)
        episodes.append(ep_local.astype(np.int64) + offset)
        offset += int(ep_local.max()) + 1
    tasks = list(lookup)
    return _from_parts(
        np.concatenate([p.images for p in parts]),
        np.concatenate([p.state for p in parts]),
        np.concatenate([p.action for p in parts]),
        np.concatenate(task_idx),
        tasks,
        np.concatenate(episodes),
        cams,
    )
