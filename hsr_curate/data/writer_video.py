"""Video features of a subset without re-encoding a frame.

LeRobot v3 packs many episodes into one mp4 and records each episode's span as
``videos/<key>/from_timestamp`` / ``to_timestamp`` in ``meta/episodes``. The reader decodes frame
``t`` of an episode at ``from_timestamp + timestamp[t]`` (``dataset_reader._query_videos``, then
``decode_video_frames`` rounds to the nearest frame index), so a frame range ``[a, b)`` of a source
episode is served by the *same* mp4 with ``from_timestamp = src_from + timestamp[a]`` and the
rebased timestamps ``timestamp[t] - timestamp[a]``. We therefore hard-link (or copy, across file
systems) each needed source mp4, renumbered compactly, and point the new episodes into it.

The cost: a linked mp4 still holds the frames of episodes that were not selected (on disk only, and
free with hard links). lerobot's ``delete_episodes`` re-encodes instead; ``hsr-curate`` never does.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from hsr_curate.errors import DataError


class VideoLinker:
    """Places source mp4 files in the output and maps their (chunk, file) indices.

    lerobot's own tools (``delete_episodes``, ``split_dataset``) assume the episodes of one mp4
    follow each other in episode order without overlapping. Segments given in any order, or
    overlapping, would break that, so a segment that starts before the end of the last one placed
    in a file goes to another *placement* of the same mp4: a second hard link inside the output
    (free, even when the first placement had to be copied from another file system).
    """

    def __init__(self, root: Path, video_path: str, chunks_size: int) -> None:
        self.root, self.video_path, self.chunks_size = root, video_path, chunks_size
        self._placements: dict[tuple[int, str, int, int], list[list]] = {}  # [(chunk, file), end_ts]
        self._next: dict[str, tuple[int, int]] = {}
        self.linked = 0
        self.copied = 0

    def _new_file(self, key: str, src: Path) -> tuple[int, int]:
        from lerobot.datasets.utils import update_chunk_file_indices

        new = self._next.get(key, (0, 0))
        self._next[key] = update_chunk_file_indices(*new, self.chunks_size)
        dst = self.root / self.video_path.format(video_key=key, chunk_index=new[0], file_index=new[1])
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, dst)
            self.linked += 1
        except OSError:  # another file system, or links not allowed: copy the bytes
            shutil.copyfile(src, dst)
            self.copied += 1
        return new

    def place(
        self,
        source_id: int,
        src_root: Path,
        src_video_path: str,
        key: str,
        chunk: int,
        file: int,
        start_ts: float,
        end_ts: float,
    ) -> tuple[int, int]:
        """(chunk_index, file_index) in the output for the span ``[start_ts, end_ts)`` of a source mp4."""
        ident = (source_id, key, int(chunk), int(file))
        placements = self._placements.setdefault(ident, [])
        for p in placements:
            if start_ts >= p[1] - 1e-6:
                p[1] = end_ts
                return p[0]
        if placements:  # same bytes again: link the first placement, inside the output
            first = placements[0][0]
            src = self.root / self.video_path.format(video_key=key, chunk_index=first[0], file_index=first[1])
        else:
            src = src_root / src_video_path.format(
                video_key=key, chunk_index=int(chunk), file_index=int(file)
            )
            if not src.is_file():
                raise DataError(f"{src}: video file missing (feature '{key}')")
        new = self._new_file(key, src)
        placements.append([new, end_ts])
        return new


def episode_video_columns(
    linker: VideoLinker,
    source_id: int,
    src_root: Path,
    src_video_path: str,
    video_keys: list[str],
    src_episode: dict,
    ts0: float,
    length: int,
    fps: int,
    whole: bool,
) -> dict:
    """``videos/<key>/*`` columns of a new episode covering ``length`` frames from source ``ts0``."""
    cols: dict = {}
    for key in video_keys:
        p = f"videos/{key}/"
        src_from = float(src_episode[p + "from_timestamp"])
        start = src_from + ts0
        end = float(src_episode[p + "to_timestamp"]) if whole else start + length / fps
        src_file = (src_episode[p + "chunk_index"], src_episode[p + "file_index"])
        chunk, file = linker.place(source_id, src_root, src_video_path, key, *src_file, start, end)
        cols.update(
            {
                p + "chunk_index": chunk,
                p + "file_index": file,
                p + "from_timestamp": start,
                p + "to_timestamp": end,
            }
        )
    return cols
