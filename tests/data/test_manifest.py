"""Provenance manifest round trip and selected frames -> segments."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from hsr_curate.data import (
    Segment,
    open_dataset,
    read_manifest,
    segments_from_frames,
    write_manifest,
    write_segments,
)
from hsr_curate.errors import DataError


def _rows(source: str) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "source": [source] * 3,
            "source_revision": ["v3.0", "v3.0", None],
            "episode_index": [1, 1, 4],
            "from_frame": [0, 10, 2],
            "to_frame": [5, 12, 9],
            "stage": ["lang", "rerank", "rerank"],
            "subtask": ["pick up the block", "open the drawer", "open the drawer"],
            "score": [0.9, 0.7, 0.4],
            "weight": [1.0, 0.5, 0.5],
        }
    )


def test_manifest_round_trip(tmp_path):
    rows = _rows("/data/prior").assign(extra=["a", "b", "c"])
    pq_path, js_path = write_manifest(tmp_path, rows, {"method": "hsr", "n_frames": 999})
    back = read_manifest(tmp_path)
    assert pq_path == tmp_path / "manifest.parquet" and back.equals(read_manifest(pq_path))
    assert list(back.columns[:9]) == list(rows.columns[:9]) and list(back["extra"]) == ["a", "b", "c"]
    assert back["to_frame"].tolist() == [5, 12, 9] and pd.isna(back["source_revision"][2])
    summary = json.loads(js_path.read_text())
    assert summary["schema_version"] == 1 and summary["method"] == "hsr"
    assert summary["n_segments"] == 3 and summary["n_source_episodes"] == 2
    assert summary["n_frames"] == 999  # the caller's summary wins over computed counts
    assert summary["stages"] == {"lang": 1, "rerank": 2}


def test_manifest_defaults_and_validation(tmp_path):
    minimal = _rows("x")[["source", "episode_index", "from_frame", "to_frame"]]
    write_manifest(tmp_path, minimal, {})
    back = read_manifest(tmp_path)
    assert back["weight"].tolist() == [1.0] * 3 and back["stage"].tolist() == [""] * 3
    with pytest.raises(DataError, match=r"columns missing: \['to_frame'\]"):
        write_manifest(tmp_path / "b", minimal.drop(columns="to_frame"), {})
    with pytest.raises(DataError, match="not a non-empty range"):
        write_manifest(tmp_path / "c", minimal.assign(to_frame=[5, 10, 2]), {})
    with pytest.raises(DataError, match="manifest not found"):
        read_manifest(tmp_path / "nowhere")
    pd.DataFrame({"source": ["x"]}).to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(DataError, match="columns missing"):
        read_manifest(tmp_path / "bad.parquet")


def test_manifest_describes_a_written_subset(img, tmp_path):
    """A manifest row per written episode lets a later stage re-derive the subset."""
    rows = _rows(str(img.root))
    segs = [Segment(int(r.episode_index), int(r.from_frame), int(r.to_frame)) for r in rows.itertuples()]
    out = write_segments(img, segs, tmp_path / "subset")
    write_manifest(out, rows, {})
    back = read_manifest(out)
    again = [Segment(int(r.episode_index), int(r.from_frame), int(r.to_frame)) for r in back.itertuples()]
    assert again == segs
    assert open_dataset(out).episodes["length"].tolist() == [s.length for s in segs]


def test_segments_from_frames():
    ep = np.array([3, 3, 3, 1, 1, 1, 3, 1, 3, 5])
    fr = np.array([4, 5, 6, 0, 1, 3, 8, 1, 5, 0])  # unsorted, a duplicate, gaps
    assert segments_from_frames(ep, fr) == [
        Segment(1, 0, 2),
        Segment(1, 3, 4),
        Segment(3, 4, 7),
        Segment(3, 8, 9),
        Segment(5, 0, 1),
    ]
    assert segments_from_frames(np.array([], dtype=int), np.array([], dtype=int)) == []
    # one long run, vectorised
    assert segments_from_frames(np.zeros(100_000, dtype=int), np.arange(100_000)) == [Segment(0, 0, 100_000)]
    with pytest.raises(DataError, match="2 episode indices but 3 frame indices"):
        segments_from_frames(np.array([0, 0]), np.array([0, 1, 2]))
