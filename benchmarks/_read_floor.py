"""The floor every subset writer is measured against: read only the frames a selection covers.

Shared by ``retrieve_speed.py`` and ``subset_write.py`` (run as scripts, so this directory is on
``sys.path``).
"""

from __future__ import annotations

import numpy as np


def read_frames(src, segs) -> int:
    """Read the rows (every column) of the frames ``segs`` cover, straight from the row groups of
    the data files that hold them: the least any writer of those frames has to do."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    base = src.episodes.set_index("episode_index")["from_index"]
    first = np.array([int(base.loc[s.episode_index]) + s.from_frame for s in segs])
    lengths = np.array([s.length for s in segs])
    want = (
        np.repeat(first, lengths)
        + np.arange(lengths.sum())
        - np.repeat(np.cumsum(lengths) - lengths, lengths)
    )
    want = np.unique(want)
    n = 0
    for f in src.data_files(sorted({s.episode_index for s in segs})):
        pf = pq.ParquetFile(f, memory_map=True)
        col = pf.schema_arrow.get_field_index("index")
        groups = []  # only the row groups holding wanted frames (by the footer's index min/max)
        for g in range(pf.metadata.num_row_groups):
            st = pf.metadata.row_group(g).column(col).statistics
            a, b = np.searchsorted(want, [st.min, st.max + 1])
            if b > a:
                groups.append(g)
        t = pf.read_row_groups(groups)
        n += t.filter(pc.is_in(t.column("index"), value_set=pa.array(want))).num_rows
    return n
