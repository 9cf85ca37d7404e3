"""What a training run is and reports: the phase plan and ``run.json``'s result, for every backend.

Its own module so the backends (:mod:`hsr_curate.train.two_stage`'s bundled policy and
:mod:`hsr_curate.train.lerobot_adapter`) share them without importing each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class PhasePlan:
    """``steps`` over a weighted mixture of named datasets."""

    name: str
    steps: int
    parts: list[tuple[str, float]]


@dataclass
class RunResult:
    out: Path
    mode: str
    policy: str
    total_steps: int
    stages: list[dict] = field(default_factory=list)
    final_loss: float | None = None
    seconds: float = 0.0
    samples_per_s: float = 0.0
    resumed_from: int | None = None
    config: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what the run warned about (short_segment_notes)

    def to_json(self) -> dict:
        d = asdict(self)
        d["out"] = str(self.out)
        return d


def short_segment_notes(lengths: Mapping[str, np.ndarray], chunk: int | None) -> list[str]:
    """A warning per retrieved set whose median episode (segment) is shorter than the policy's action
    chunk. Frame-level methods (HSR's rerank, BR, IWR, FR) cut the prior into many short segments;
    a chunk that runs past a segment's end is masked (``action_is_pad`` in lerobot), so such frames
    teach mostly the next few actions, which a chunked policy (ACT, the bundled one) may not expect."""
    if not chunk or chunk <= 1:
        return []
    out = []
    for name, lens in lengths.items():
        lens = np.asarray(lens)
        if name == "target" or not len(lens):
            continue
        median = float(np.median(lens))
        if median < chunk:
            short = float(np.mean(lens < chunk))
            out.append(
                f"train: {name}: median segment {median:g} frames, shorter than the action chunk "
                f"({chunk}); {100 * short:.0f}% of its {len(lens)} segments are, so most of their "
                "chunks run past the segment's end and are masked"
            )
    return out


def describe_stages(plans: list[PhasePlan], frames: dict[str, int], sets: dict) -> list[dict]:
    """What each phase trained on, for ``run.json``'s ``stages`` (shared by every training backend).

    ``root`` names the dataset each set was read from (``target`` is "the dataset ``--target``
    named", which for a base policy is a prior; a ``--no-copy`` retrieval's sets read the prior).
    """
    return [
        {
            "name": p.name,
            "steps": p.steps,
            "datasets": {
                n: {
                    "root": str(getattr(sets[n], "src", sets[n]).root),
                    "weight": w,
                    "frames": frames[n],
                    "episodes": int(sets[n].num_episodes),
                    "frame_weights": getattr(sets[n], "frame_weights", lambda: None)() is not None,
                }  # fmt: skip
                for n, w in p.parts
            },
        }
        for p in plans
    ]
