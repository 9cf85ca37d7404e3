"""Instruction featurisation for skill discovery: the *same* function at cluster and assign time.

``plain`` is the paper's variant: the sentence embedding of the whole instruction. ``skill`` is
what makes clusters skills rather than object groups: a weighted concatenation of

* the embedding of the action text (:func:`hsr_curate.skills.parse.action_text`, objects masked),
* the embedding of the whole instruction (so same-verb skills can still split by object type),
* explicit polarity features (open/close, on/off, up/down, stack/unstack), because the embedder
  puts antonymous verbs at cosine ~0.9.

Each block is unit-norm and scaled by ``sqrt(weight)``, so the cosine of two feature vectors is the
weight-averaged cosine of their blocks; weights live in :class:`FeatureSpec` and are saved in
``skills.json`` so :meth:`SkillSet.assign` reproduces the featurisation exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from hsr_curate.errors import HsrError
from hsr_curate.skills.parse import POLARITY_AXES, action_text, polarity


@dataclass(frozen=True)
class FeatureSpec:
    kind: Literal["skill", "plain"] = "skill"
    # chosen on the embedded benchmark's prior and a hand-labelled LIBERO-90 list
    # (benchmarks/cluster_quality.py); the action text carries the skill, polarity splits antonyms
    w_action: float = 0.6
    w_full: float = 0.1
    w_polarity: float = 0.3

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> FeatureSpec:
        return cls(**(d or {}))


def check_texts(texts: list[str], where: str = "instructions") -> None:
    bad = [i for i, t in enumerate(texts) if not isinstance(t, str) or not t.strip()]
    if bad:
        raise HsrError(f"{where}: {len(bad)} empty task string(s) (first at position {bad[0]})")


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, 1e-12)


def featurize(texts: list[str], embedder, spec: FeatureSpec) -> np.ndarray:
    """float32 [n, d], rows L2-normalised (cosine = inner product)."""
    texts = list(texts)
    check_texts(texts)
    big = len(texts) >= 2000  # a bar only where embedding takes a while
    full = embedder.embed(texts, show_progress=big)
    if spec.kind == "plain":
        return _unit(full).astype(np.float32)
    if spec.kind != "skill":
        raise HsrError(f"features: unknown kind '{spec.kind}' (expected skill or plain)")
    actions = [action_text(t) for t in texts]
    act = embedder.embed(actions, show_progress=big)
    pol = np.array([[polarity(t)[a] for a in POLARITY_AXES] for t in texts], dtype=np.float32)
    # not normalised: an instruction without polar verbs has a zero block and is pulled nowhere
    blocks = [np.sqrt(spec.w_action) * act, np.sqrt(spec.w_full) * full, np.sqrt(spec.w_polarity) * pol]
    return _unit(np.concatenate(blocks, axis=1)).astype(np.float32)
