"""Weighted frame samplers for trainers that co-train on target demos and retrieved data.

lerobot trains on one dataset with uniform (episode-aware) sampling and has no multi-dataset
mixing, so a co-training ratio or the manifest's per-segment weights need a custom ``Sampler``.
Every sampler here draws dataset indices i.i.d. with replacement, is seeded (the draw order is a
pure function of ``(seed, epoch)``, so runs reproduce), and has ``__len__`` = draws per epoch.

- :class:`WeightedFrameSampler`: per-frame weights over any map-style dataset (a ``LeRobotDataset``
  or a ``torch.utils.data.ConcatDataset`` of target + retrieved).
- :func:`cotraining_sampler`: a fixed ``target_ratio`` share over ``ConcatDataset([target, retrieved])``.
- :class:`ManifestSampler`: frames of the *source* (prior) dataset inside the manifest's ranges,
  weighted by the manifest — train on the retrieval without copying a frame.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from torch.utils.data import Sampler

from hsr_curate.config import TrainConfig, config_default
from hsr_curate.errors import DataError, HsrError


class WeightedFrameSampler(Sampler[int]):
    """Draw ``num_samples`` indices per epoch with probability proportional to ``weights``."""

    def __init__(self, weights: Sequence[float] | np.ndarray, num_samples: int | None = None, seed: int = 0):
        w = np.asarray(weights, dtype=np.float64).ravel()
        if w.size == 0 or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise HsrError("sampler weights must be finite, non-negative and not all zero")
        self.p = w / w.sum()
        self.num_samples = int(num_samples) if num_samples is not None else int(w.size)
        if self.num_samples <= 0:
            raise HsrError(f"sampler num_samples must be positive, got {num_samples}")
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def draw(self, epoch: int | None = None) -> np.ndarray:
        """The indices of one epoch (default: the current one), without advancing it."""
        rng = np.random.default_rng([self.seed, self.epoch if epoch is None else epoch])
        return rng.choice(self.p.size, size=self.num_samples, replace=True, p=self.p)

    def __iter__(self) -> Iterator[int]:
        idx = self.draw()
        self.epoch += 1
        return iter(idx.tolist())

    def __len__(self) -> int:
        return self.num_samples


def mixture_weights(
    n_target: int,
    n_retrieved: int,
    target_ratio: float,
    retrieved_weights: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """Per-frame weights over ``[target frames, retrieved frames]`` giving target a ``target_ratio`` share.

    Target frames are uniform; retrieved frames follow ``retrieved_weights`` (e.g. manifest weights).
    """
    if not 0 <= target_ratio <= 1:
        raise HsrError(f"target_ratio must be in [0, 1], got {target_ratio}")
    if (n_target <= 0 and target_ratio > 0) or (n_retrieved <= 0 and target_ratio < 1):
        raise HsrError(
            f"target_ratio {target_ratio} impossible with {n_target} target / {n_retrieved} retrieved frames"
        )
    rw = (
        np.ones(n_retrieved) if retrieved_weights is None else np.asarray(retrieved_weights, dtype=np.float64)
    )
    if rw.shape != (n_retrieved,):
        raise HsrError(f"retrieved_weights has {rw.size} entries for {n_retrieved} retrieved frames")
    if n_retrieved and rw.sum() <= 0:
        raise HsrError("retrieved_weights are all zero")
    tw = np.full(n_target, target_ratio / max(1, n_target))
    rw = rw / rw.sum() * (1 - target_ratio) if n_retrieved else rw
    return np.concatenate([tw, rw])


def cotraining_sampler(
    n_target: int,
    n_retrieved: int,
    target_ratio: float = config_default(TrainConfig, "target_ratio"),
    retrieved_weights: Sequence[float] | np.ndarray | None = None,
    num_samples: int | None = None,
    seed: int = config_default(TrainConfig, "seed"),
) -> WeightedFrameSampler:
    """A sampler for ``ConcatDataset([target, retrieved])`` (target first) at a fixed target share
    (by default the train stage's, so a lerobot co-training run mixes as ``train --mode cotrain``)."""
    w = mixture_weights(n_target, n_retrieved, target_ratio, retrieved_weights)
    return WeightedFrameSampler(w, num_samples=num_samples or n_target + n_retrieved, seed=seed)


def subset_frame_weights(out_dir: str | Path, subset: str | Path, stage: str) -> np.ndarray:
    """Per-frame manifest weights for a written subset, in its frame order (see
    :func:`hsr_curate.export.weights.subset_weights`)."""
    from hsr_curate.data import read_manifest
    from hsr_curate.export.weights import subset_weights

    rows = read_manifest(out_dir)
    try:
        return subset_weights(rows[rows["stage"] == stage], subset)["weight"].to_numpy()
    except DataError as e:
        raise DataError(f"{e} ('{stage}' rows of {Path(out_dir) / 'manifest.parquet'})") from e


class ManifestSampler(Sampler[int]):
    """Global frame indices of the source dataset, drawn inside the manifest's ranges by weight.

    Each frame of row ``r`` has weight ``weight_r``; a row is drawn with probability ∝
    ``weight_r * length_r`` and a frame uniformly inside it. Use with the source opened whole
    (``LeRobotDataset(repo_id, root=prior)``, no ``episodes=`` filter) so index = global index.
    """

    def __init__(
        self,
        from_index: Sequence[int],
        to_index: Sequence[int],
        weights: Sequence[float] | None = None,
        num_samples: int | None = None,
        seed: int = 0,
    ):
        self.start = np.asarray(from_index, dtype=np.int64)
        self.length = np.asarray(to_index, dtype=np.int64) - self.start
        if self.start.size == 0 or (self.length <= 0).any():
            raise HsrError("manifest sampler needs at least one non-empty [from_index, to_index) range")
        w = np.ones(self.start.size) if weights is None else np.asarray(weights, dtype=np.float64)
        self._rows = WeightedFrameSampler(
            w * self.length, num_samples=num_samples or int(self.length.sum()), seed=seed
        )

    @classmethod
    def from_manifest(
        cls,
        manifest: str | Path | pd.DataFrame,
        source_episodes: pd.DataFrame | None = None,
        stage: str | None = None,
        num_samples: int | None = None,
        seed: int = 0,
    ) -> ManifestSampler:
        """From ``manifest.parquet`` (or an export's), rows of ``stage`` (default: all).

        Global indices come from the export's ``from_index``/``to_index`` columns, else from
        ``source_episodes`` (``Source.episodes``: ``episode_index``, ``from_index``).
        """
        if isinstance(manifest, pd.DataFrame):
            rows = manifest
        else:
            from hsr_curate.data import read_manifest

            rows = read_manifest(manifest)
        if stage is not None:
            rows = rows[rows["stage"] == stage]
        if rows.empty:
            raise HsrError(f"manifest has no rows{f' for stage {stage!r}' if stage else ''}")
        if "from_index" in rows and "to_index" in rows:
            start, stop = rows["from_index"].to_numpy(), rows["to_index"].to_numpy()
        elif source_episodes is not None:
            offset = source_episodes.set_index("episode_index")["from_index"]
            missing = sorted(set(rows["episode_index"]) - set(offset.index))
            if missing:
                raise DataError(f"manifest episodes {missing[:5]} are not in the source dataset")
            base = offset.loc[rows["episode_index"].to_numpy()].to_numpy()
            start, stop = base + rows["from_frame"].to_numpy(), base + rows["to_frame"].to_numpy()
        else:
            raise HsrError(
                "manifest has no from_index/to_index columns: pass source_episodes (Source.episodes)"
            )
        return cls(start, stop, rows["weight"].to_numpy(), num_samples=num_samples, seed=seed)

    @property
    def seed(self) -> int:
        return self._rows.seed

    def set_epoch(self, epoch: int) -> None:
        self._rows.set_epoch(epoch)

    def draw(self, epoch: int | None = None) -> np.ndarray:
        rows = self._rows.draw(epoch)
        e = self._rows.epoch if epoch is None else epoch
        rng = np.random.default_rng([self._rows.seed, e, 1])
        return self.start[rows] + (rng.random(rows.size) * self.length[rows]).astype(np.int64)

    def __iter__(self) -> Iterator[int]:
        idx = self.draw()
        self._rows.epoch += 1
        return iter(idx.tolist())

    def __len__(self) -> int:
        return len(self._rows)
