"""Episode-level baselines: Random, All and Language (paper Table I).

- ``random``: ``random_fraction`` (10%) of the prior's episodes, drawn with ``--seed``.
- ``all``: the whole prior (its budget is the prior).
- ``language``: top-M episodes by cosine to the *full* target instruction (no decomposition), the
  same language stage HSR runs per subtask; ``--plan`` is accepted and ignored.
"""

from __future__ import annotations

import numpy as np

from hsr_curate.config import RetrieveConfig
from hsr_curate.retrieve.base import LANGUAGE_FIELDS, RetrievalContext, Selection
from hsr_curate.retrieve.frames import episode_rows, resolve_count
from hsr_curate.retrieve.hsr import language_rows


class RandomEpisodes:
    name = "random"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return ("random_fraction", "seed")

    def select(self, ctx: RetrievalContext) -> Selection:
        eps = ctx.prior_episodes
        k = resolve_count(ctx.cfg.random_fraction, len(eps), "random_fraction")
        pick = np.sort(np.random.default_rng(ctx.cfg.seed).choice(len(eps), size=k, replace=False))
        rows = episode_rows(eps.iloc[pick], "random")
        stats = {
            "fraction": ctx.cfg.random_fraction,
            "seed": ctx.cfg.seed,
            "features": "none (random episodes)",
        }
        return Selection(rows, stats)


class AllEpisodes:
    name = "all"
    decomposes = False
    ranks_language = False

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return ()

    def select(self, ctx: RetrievalContext) -> Selection:
        return Selection(episode_rows(ctx.prior_episodes, "all"), {"features": "none (every episode)"})


class LanguageOnly:
    name = "language"
    decomposes = False
    ranks_language = True

    def reads(self, cfg: RetrieveConfig) -> tuple[str, ...]:
        return LANGUAGE_FIELDS

    def select(self, ctx: RetrievalContext) -> Selection:
        rows, stats = language_rows(ctx, [ctx.demos.task])
        return Selection(rows, stats)
