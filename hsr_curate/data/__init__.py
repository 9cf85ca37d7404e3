"""LeRobot I/O: open datasets, read them columnar, write subsets/merges, record provenance."""

from hsr_curate.data.manifest import read_manifest, segments_from_frames, write_manifest
from hsr_curate.data.mapping import PRESETS, FeatureMapping, load_mapping
from hsr_curate.data.source import Segment, Source, open_dataset
from hsr_curate.data.synthetic import make_synthetic_dataset
from hsr_curate.data.writer import merge_datasets, write_episodes, write_segments

__all__ = [
    "PRESETS",
    "FeatureMapping",
    "Segment",
    "Source",
    "load_mapping",
    "make_synthetic_dataset",
    "open_dataset",
    "merge_datasets",
    "read_manifest",
    "segments_from_frames",
    "write_episodes",
    "write_manifest",
    "write_segments",
]
