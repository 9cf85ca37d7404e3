"""The registry behind ``--method``: name → a :class:`RetrievalMethod` factory.

Budgets (so retrieved sizes are comparable): ``hsr`` keeps F% of its D_lang frames; ``language``
M episodes for the full instruction; ``random`` 10% of the prior's episodes; ``all`` everything;
``br``, ``iwr`` and ``strap`` keep exactly HSR's frame count on the same target and plan
(``budget_frames`` overrides).

``flow`` (Flow Retrieval, Lin et al. 2024) is not offered: it encodes optical flow from a pretrained
flow network (GMFlow) into a learned flow VAE, and no such weights can be loaded offline here.
OpenCV's classical Farneback flow is installed, but on the benchmark's 32-64 px renders it would be
a different method under the same name, so we do not ship it.
"""

from __future__ import annotations

from collections.abc import Callable

from hsr_curate.errors import ConfigError
from hsr_curate.retrieve.base import RetrievalMethod
from hsr_curate.retrieve.baselines.br import BehaviorRetrieval
from hsr_curate.retrieve.baselines.iwr import ImportanceWeightedRetrieval
from hsr_curate.retrieve.baselines.simple import AllEpisodes, LanguageOnly, RandomEpisodes
from hsr_curate.retrieve.baselines.strap import STRAP
from hsr_curate.retrieve.hsr import HSR

METHODS: dict[str, Callable[[], RetrievalMethod]] = {
    "hsr": HSR,
    "random": RandomEpisodes,
    "all": AllEpisodes,
    "language": LanguageOnly,
    "br": BehaviorRetrieval,
    "iwr": ImportanceWeightedRetrieval,
    "strap": STRAP,
}
#: not implemented, with the reason users see
UNAVAILABLE = {
    "flow": "Flow Retrieval needs a pretrained optical-flow network (GMFlow/RAFT weights) that cannot be "
    "loaded offline here (see hsr_curate/retrieve/methods.py)",
}


def get_method(name: str) -> RetrievalMethod:
    if name in UNAVAILABLE:
        raise ConfigError(f"--method: '{name}' is not available: {UNAVAILABLE[name]}")
    if name not in METHODS:
        raise ConfigError(f"--method: unknown method '{name}' (choose from {', '.join(METHODS)})")
    return METHODS[name]()
