"""Feature mapping: the pipeline speaks canonical names, datasets keep their own keys.

Canonical names are ``state``, ``action``, ``images.<camera>``, ``instruction`` and ``success``. A
mapping says which dataset key each one is. Presets cover the LeRobot LIBERO layout (also the
embedded benchmark's) and lerobot's own DROID 1.0.1 port
(``examples/port_datasets/droid_rlds/port_droid.py``); users pass their own as a dict or YAML file.

``instruction`` may list several keys: the *variants* of an episode's instruction (DROID annotates
up to three paraphrases). ``task`` means the LeRobot task string; per-frame ``string`` features are
read from each episode's first frame. ``success`` names a per-episode success flag (a per-frame
``bool`` feature, constant over the episode, or a ``meta/episodes`` column).

A preset's ``instruction`` and ``success`` keys are *soft*: keys the dataset lacks are skipped
(instructions fall back to ``task``; no flag means every episode counts as successful). Keys the
user names (``--instruction-keys``, ``--success-key``, a YAML mapping) are *strict*: a missing one
is an error naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hsr_curate.config import load_yaml_file
from hsr_curate.errors import ConfigError, DataError

INSTRUCTION_TASK = "task"  # the LeRobot per-frame task string
DROID_INSTRUCTIONS = ["language_instruction", "language_instruction_2", "language_instruction_3"]
DROID_CAMERAS = {
    "images.exterior_1": "observation.images.exterior_1_left",
    "images.exterior_2": "observation.images.exterior_2_left",
    "images.wrist": "observation.images.wrist_left",
}

PRESETS: dict[str, dict[str, str | list[str]]] = {
    # LeRobot-format LIBERO (HuggingFaceVLA/libero and friends) and hsr-curate's embedded benchmark.
    "libero": {
        "state": "observation.state",
        "action": "action",
        "images.image": "observation.images.image",
        "images.wrist_image": "observation.images.wrist_image",
        "environment_state": "observation.environment_state",  # privileged object state (sim only)
        "instruction": INSTRUCTION_TASK,
    },
    # lerobot's DROID 1.0.1 port: joint positions + gripper for both state and action (the port's
    # own `observation.state` / `action`), two exterior cameras and a wrist camera, three
    # instruction variants, and the port's per-episode success flag.
    "droid": {
        "state": "observation.state",
        "action": "action",
        **DROID_CAMERAS,
        "instruction": list(DROID_INSTRUCTIONS),
        "success": "is_episode_successful",
    },
    # The same port in cartesian space: end-effector pose + gripper for state and for action
    # (absolute cartesian targets, matching the state's space), from the port's split keys.
    "droid_cartesian": {
        "state": ["observation.state.cartesian_position", "observation.state.gripper_position"],
        "action": ["action.cartesian_position", "action.gripper_position"],
        **DROID_CAMERAS,
        "instruction": list(DROID_INSTRUCTIONS),
        "success": "is_episode_successful",
    },
}
#: canonical names whose preset keys may be absent from a dataset (see the module docstring)
SOFT = ("instruction", "success")
#: the canonical names a mapping may set (besides ``images.<camera>``); the ones that may list
#: several keys (concatenated features, or instruction variants)
CANONICAL = ("state", "action", "environment_state", "instruction", "success")
MULTI_KEY = ("state", "action", "environment_state", "instruction")
TEXT_DTYPES = ("string", "str")


@dataclass(frozen=True)
class FeatureMapping:
    """Canonical name → dataset key (or a list of keys concatenated along the last axis).

    ``strict`` lists the canonical names the user set explicitly (their keys must exist).
    """

    name: str
    keys: dict[str, str | list[str]] = field(default_factory=dict)
    strict: frozenset[str] = frozenset()

    def get(self, canonical: str) -> list[str]:
        v = self.keys.get(canonical)
        if v is None:
            return []
        return list(v) if isinstance(v, list) else [v]

    @property
    def image_names(self) -> list[str]:
        return [k for k in self.keys if k.startswith("images.")]

    def with_overrides(
        self, instruction_keys: list[str] | None = None, success_key: str | None = None
    ) -> FeatureMapping:
        """This mapping with ``--instruction-keys`` / ``--success-key`` applied (both become strict)."""
        keys, strict = dict(self.keys), set(self.strict)
        if instruction_keys:
            keys["instruction"] = list(instruction_keys)
            strict.add("instruction")
        if success_key:
            keys["success"] = success_key
            strict.add("success")
        return replace(self, keys=keys, strict=frozenset(strict))

    def validate(
        self, features: dict[str, dict], where: str, required: tuple[str, ...] = ("state", "action")
    ):
        """Raise a clear error naming dataset and key if a required feature is absent."""
        for canonical in required:
            keys = self.get(canonical)
            if not keys:
                raise DataError(f"{where}: mapping '{self.name}' has no key for '{canonical}'")
            for key in keys:
                if key not in features:
                    raise DataError(
                        f"{where}: feature '{key}' (mapped from '{canonical}' by '{self.name}') "
                        f"not in dataset; features: {sorted(features)}"
                    )

    def instruction_keys(self, features: dict[str, dict], where: str) -> list[str]:
        """The instruction variant keys this dataset has, in order (``task`` when none)."""
        keys = self.get("instruction") or [INSTRUCTION_TASK]
        found = []
        for k in keys:
            if k == INSTRUCTION_TASK:
                found.append(k)
                continue
            ft = features.get(k)
            if ft is None:
                if "instruction" in self.strict:
                    raise DataError(
                        f"{where}: instruction key '{k}' (mapping '{self.name}') not in dataset; "
                        f"string features: {sorted(n for n, f in features.items() if _is_text(f))}"
                    )
                continue
            if not _is_text(ft):
                raise DataError(f"{where}: instruction key '{k}' has dtype '{ft.get('dtype')}', not string")
            found.append(k)
        return found or [INSTRUCTION_TASK]

    def success_key(self, features: dict[str, dict], episode_columns: list[str], where: str) -> str | None:
        """The success flag's key (a per-frame feature or a ``meta/episodes`` column), or None."""
        keys = self.get("success")
        if not keys:
            return None
        if len(keys) > 1:
            raise DataError(f"{where}: mapping '{self.name}': 'success' takes one key, got {keys}")
        k = keys[0]
        if k in features:
            ft = features[k]
            if ft.get("dtype") not in ("bool", "int8", "int16", "int32", "int64", "uint8"):
                raise DataError(f"{where}: success key '{k}' has dtype '{ft.get('dtype')}', not bool")
            if int(np.prod(ft.get("shape") or [1])) != 1:
                raise DataError(f"{where}: success key '{k}' has shape {ft.get('shape')}, not (1,)")
            return k
        if k in episode_columns:
            return k
        if "success" in self.strict:
            raise DataError(
                f"{where}: success key '{k}' (mapping '{self.name}') is neither a feature nor a "
                "meta/episodes column"
            )
        return None

    def present_images(self, features: dict[str, dict]) -> dict[str, str]:
        """Canonical camera name → dataset key for the cameras this dataset actually has."""
        out = {}
        for name in self.image_names:
            keys = self.get(name)
            if keys and keys[0] in features:
                out[name] = keys[0]
        if not out:  # fall back to every camera feature the dataset declares
            for key, ft in features.items():
                if ft.get("dtype") in ("image", "video"):
                    out["images." + key.split(".")[-1]] = key
        return out

    def matches(self, features: dict[str, dict]) -> bool:
        """Every state/action key exists (what auto-detection needs at the least)."""
        return all(k in features for c in ("state", "action") for k in self.get(c))

    def complete(self, features: dict[str, dict]) -> bool:
        """Every key of the mapping exists (``task`` is always there)."""
        return all(k == INSTRUCTION_TASK or k in features for c in self.keys for k in self.get(c))


def _is_text(ft: dict) -> bool:
    return ft.get("dtype") in TEXT_DTYPES


def check_mapping(data: dict, where: str) -> None:
    """A user's mapping names only canonical names, each with a key or (where allowed) a list of
    keys: a misspelt name (``sucess``) would otherwise be ignored, and the run would go on with no
    success filter or with instructions from ``task``, without a word."""
    for name, value in data.items():
        name = str(name)
        if name not in CANONICAL and not (name.startswith("images.") and len(name) > len("images.")):
            raise ConfigError(
                f"{where}: unknown canonical name '{name}' (a mapping sets {', '.join(CANONICAL)} "
                "or images.<camera>, each to a dataset key)"
            )
        many = isinstance(value, list) and name in MULTI_KEY
        keys = value if many else [value]
        if not keys or not all(isinstance(k, str) and k.strip() for k in keys):
            kind = "a dataset key or a list of keys" if name in MULTI_KEY else "one dataset key"
            raise ConfigError(f"{where}: '{name}' must be {kind} (got {value!r})")


def load_mapping(
    spec: str | dict | FeatureMapping | None, features: dict[str, dict] | None = None
) -> FeatureMapping:
    """A preset name, a YAML file path, a dict, or None (auto).

    Auto picks the first preset all of whose keys exist, else the first whose state and action
    exist (so a DROID port is read as ``droid``, a LIBERO layout as ``libero``).
    """
    if isinstance(spec, FeatureMapping):
        return spec
    if isinstance(spec, dict):
        check_mapping(spec, "mapping")
        return FeatureMapping("custom", dict(spec), frozenset(k for k in spec if k in SOFT))
    if spec is None:
        if features is not None:
            presets = [FeatureMapping(n, dict(k)) for n, k in PRESETS.items()]
            for test in (FeatureMapping.complete, FeatureMapping.matches):
                for m in presets:
                    if test(m, features):
                        return m
        return FeatureMapping("libero", dict(PRESETS["libero"]))
    if spec in PRESETS:
        return FeatureMapping(spec, dict(PRESETS[spec]))
    p = Path(spec)
    if p.suffix in (".yaml", ".yml", ".json") and p.exists():
        data = load_yaml_file(p, what="feature mapping")
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: a feature mapping must be a mapping of canonical name -> key")
        check_mapping(data, str(p))
        return FeatureMapping(p.stem, data, frozenset(k for k in data if k in SOFT))
    raise ConfigError(f"unknown feature mapping '{spec}' (presets: {', '.join(PRESETS)}, or a YAML file)")


def split_keys(value: str | list[str] | None) -> list[str] | None:
    """``--instruction-keys a,b`` (or repeated) → ``["a", "b"]``; None when not given."""
    if value is None:
        return None
    parts = [value] if isinstance(value, str) else list(value)
    out = [k.strip() for p in parts for k in p.split(",") if k.strip()]
    if not out:
        raise ConfigError("--instruction-keys: give at least one key")
    return out


def _axes(ft: dict) -> list[str] | None:
    names = ft.get("names")
    if isinstance(names, dict):
        names = next(iter(names.values()), None)
    return [str(n) for n in names] if isinstance(names, list) else None


def describe_mapping(src) -> dict:
    """What each canonical name of ``src.mapping`` resolves to in ``src`` (``info --mapping``).

    ``problems`` lists what would stop the pipeline (a missing state/action key, a bad instruction
    or success key); ``ok`` is True when there are none.
    """
    feats, where = src.features, f"{src.root}/meta/info.json"
    m: FeatureMapping = src.mapping
    ep_cols = list(src.meta.episodes.column_names) if src.meta.episodes is not None else []
    rows, problems = [], []

    def key_info(k: str) -> dict:
        if k == INSTRUCTION_TASK:
            return {"key": k, "present": True, "dtype": "task", "shape": [1]}
        ft = feats.get(k)
        if ft is None:
            return {"key": k, "present": k in ep_cols, **({"dtype": "meta/episodes"} if k in ep_cols else {})}
        return {"key": k, "present": True, "dtype": ft.get("dtype"), "shape": list(ft.get("shape") or []),
                "axes": _axes(ft)}  # fmt: skip

    for canonical in ("state", "action"):
        keys = [key_info(k) for k in m.get(canonical)]
        if not keys:
            problems.append(f"{where}: mapping '{m.name}' has no key for '{canonical}'")
        for k in keys:
            if not k["present"]:
                problems.append(f"{where}: feature '{k['key']}' (for '{canonical}') not in dataset")
        dims = sum(int(np.prod(k["shape"])) for k in keys if k["present"])
        rows.append({"canonical": canonical, "keys": keys, "dims": dims, "used": [k["key"] for k in keys]})
    for name, key in m.present_images(feats).items():
        rows.append({"canonical": name, "keys": [key_info(key)], "used": [key]})
    for name in m.image_names:
        if name not in m.present_images(feats):
            rows.append({"canonical": name, "keys": [key_info(k) for k in m.get(name)], "used": []})
    try:
        used = m.instruction_keys(feats, where)
    except DataError as e:
        problems.append(str(e))
        used = []
    keys = [key_info(k) for k in m.get("instruction") or [INSTRUCTION_TASK]]
    rows.append({"canonical": "instruction", "keys": keys, "used": used, "fallback": INSTRUCTION_TASK})
    try:
        success = m.success_key(feats, ep_cols, where)
    except DataError as e:
        problems.append(str(e))
        success = None
    rows.append(
        {"canonical": "success", "keys": [key_info(k) for k in m.get("success")],
         "used": [success] if success else []}
    )  # fmt: skip
    return {"name": m.name, "rows": rows, "problems": problems, "ok": not problems}
