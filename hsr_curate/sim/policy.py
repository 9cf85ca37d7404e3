"""The policy interface the benchmark evaluates, and checkpoint loading by ``policy.json`` type.

A policy sees only what a real robot would: ``obs`` with the dataset keys
(``observation.state`` float32[8], ``observation.images.image`` and
``observation.images.wrist_image`` uint8 HxWx3) and the instruction string.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from hsr_curate.errors import HsrError

#: policy.json "type" -> "module:function" returning a Policy (imported lazily)
LOADERS: dict[str, str] = {
    "bundled": "hsr_curate.train.policy:load_checkpoint",
    "lerobot": "hsr_curate.train.lerobot_adapter:load_checkpoint",
}


@runtime_checkable
class Policy(Protocol):
    def reset(self) -> None:
        """Forget any per-episode state (action queues, history)."""

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        """The next 7-d action (eef delta pos 3, delta rot 3, gripper)."""


def load_policy(path: str | Path) -> Policy:
    """Load the checkpoint at ``path`` with the loader its ``policy.json`` ``type`` names."""
    path = Path(path)
    pj = path / "policy.json"
    if not pj.is_file():
        raise HsrError(f"{pj}: not found (--policy must be a checkpoint directory)")
    try:
        kind = json.loads(pj.read_text()).get("type")
    except json.JSONDecodeError as e:
        raise HsrError(f"{pj}: not valid JSON ({e.msg})") from e
    if kind not in LOADERS:
        raise HsrError(f"{pj}: field 'type' is {kind!r}; expected one of {', '.join(LOADERS)}")
    module, func = LOADERS[kind].split(":")
    return getattr(importlib.import_module(module), func)(path)


class NoopPolicy:
    """Holds still with the gripper open: the floor every learned policy should beat."""

    def reset(self) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        a = np.zeros(7, np.float32)
        a[6] = -1.0
        return a
