"""The total order every top-k uses: per-shard top-k merged equals one global top-k."""

from __future__ import annotations

import numpy as np


def stable_top(score: np.ndarray, index: np.ndarray, k: int) -> np.ndarray:
    """Positions of the ``k`` best rows: highest score first, ties by lowest ``index``.

    A total order, so per-shard top-k followed by this merge equals one global top-k exactly
    (what the sharded engines rely on).
    """
    return np.lexsort((index, -np.asarray(score)))[:k]
