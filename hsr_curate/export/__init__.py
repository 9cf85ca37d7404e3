"""Hand-off to external trainers: verified LeRobot subsets, source manifests, weighted samplers."""

from hsr_curate.export.handoff import export_lerobot, export_manifest, find_subsets, train_command
from hsr_curate.export.sampler import (
    ManifestSampler,
    WeightedFrameSampler,
    cotraining_sampler,
    mixture_weights,
    subset_frame_weights,
)

__all__ = [
    "ManifestSampler",
    "WeightedFrameSampler",
    "cotraining_sampler",
    "export_lerobot",
    "export_manifest",
    "find_subsets",
    "mixture_weights",
    "subset_frame_weights",
    "train_command",
]
