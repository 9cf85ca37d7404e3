"""``skills.json`` as an object: load, assign any text to a skill, read and update confidences.

The planner and retrieval map subtasks to skills with :meth:`SkillSet.assign`, which featurises
text exactly as ``cluster`` did (feature spec and embedder model are stored in ``skills.json``);
``score`` fills confidences through :meth:`SkillSet.with_confidence` + :meth:`SkillSet.save`, so no
stage rewrites the format by hand. Centroids live beside it in ``centroids.npy``; a skills dir
without that file (hand-written, or an older copy) gets them recomputed from its instruction lists.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from hsr_curate.errors import DataError, HsrError
from hsr_curate.fsutil import atomic_file, write_text_atomic
from hsr_curate.skills.features import FeatureSpec, featurize

SCHEMA_VERSION = 1
SKILLS_FILE = "skills.json"
CENTROIDS_FILE = "centroids.npy"
EPISODE_SKILLS_FILE = "episode_skills.parquet"
CONFIDENCE_KEYS = ("L_val", "H", "L_norm", "H_norm", "C", "n_val")


def prior_fingerprint(episodes) -> str:
    """Content fingerprint of what skills are computed from: each episode's index, tasks, length.

    Recorded in ``skills.json`` (``source.fingerprint``) by ``cluster`` and checked by ``score``
    and ``retrieve``, so a skills dir is never used with another prior, wherever either was moved
    (a copy of the prior, or one with ``--materialize``'s extra column, keeps the fingerprint).
    """
    from hsr_curate.cache import stable_hash

    rows = zip(episodes["episode_index"], episodes["tasks"], episodes["length"], strict=True)
    return stable_hash("prior-episodes-v1", [[int(e), [str(t) for t in ts], int(n)] for e, ts, n in rows])


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _text_list(v: object) -> bool:
    return isinstance(v, list) and all(isinstance(t, str) for t in v)


def check_skills_data(data: object, f: str | Path = SKILLS_FILE) -> None:
    """Refuse a malformed ``skills.json`` with one line naming ``f``, the skill and the field.

    Every reader goes through :meth:`SkillSet.load`, so a hand-edited file fails here, before any
    planning or retrieval, instead of as a ``KeyError`` deep inside, or (a bad ``confidence``) as
    a plan silently ranked with C = 1.
    """
    if not isinstance(data, dict):
        raise DataError(f"{f}: expected a JSON object")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise DataError(f"{f}: schema_version {data.get('schema_version')!r} (expected {SCHEMA_VERSION})")
    skills = data.get("skills")
    if not isinstance(skills, list) or not skills:
        raise DataError(f"{f}: field 'skills' missing or empty")
    for i, s in enumerate(skills):
        where = f"{f}: skill {i}"
        if not isinstance(s, dict):
            raise DataError(f"{where}: expected an object, got {type(s).__name__}")
        if "name" not in s:
            raise DataError(f"{where}: field 'name' missing")
        if not isinstance(s["name"], str) or not s["name"].strip():
            raise DataError(f"{where}: field 'name' must be a non-empty string (got {s['name']!r})")
        if "skill_index" not in s:
            raise DataError(f"{where}: field 'skill_index' missing")
        v = s["skill_index"]
        if isinstance(v, bool) or not isinstance(v, int) or v != i:
            raise DataError(f"{where}: field 'skill_index' must be its position in 'skills', {i} (got {v!r})")
        for key in ("instructions", "examples"):
            if s.get(key) is not None and not _text_list(s[key]):
                raise DataError(f"{where}: field '{key}' must be a list of strings")
        _check_confidence(s.get("confidence"), where)


def _check_confidence(c: object, where: str) -> None:
    """``confidence`` is null (unscored) or ``score``'s object whose ``C`` is a number in (0, 1]."""
    if c is None:
        return
    if not isinstance(c, dict):
        raise DataError(
            f"{where}: field 'confidence' must be null or an object with 'C', a number in (0, 1] (got {c!r})"
        )
    if "C" not in c:
        raise DataError(
            f"{where}: field 'confidence.C' missing (a number in (0, 1], from `hsr-curate score`)"
        )
    value = c["C"]
    if not _is_number(value) or not 0 < value <= 1:
        raise DataError(f"{where}: field 'confidence.C' must be a number in (0, 1] (got {value!r})")


class SkillSet:
    """A discovered skill set; ``data`` is the parsed ``skills.json``."""

    def __init__(self, data: dict, centroids: np.ndarray | None = None, root: Path | None = None):
        if data.get("schema_version") != SCHEMA_VERSION:
            raise DataError(
                f"{root or SKILLS_FILE}: schema_version {data.get('schema_version')!r} (expected 1)"
            )
        self.data = data
        self.root = Path(root) if root else None
        self._centroids = None if centroids is None else np.asarray(centroids, dtype=np.float32)
        self._embedder = None

    # -- io ---------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> SkillSet:
        path = Path(path)
        f = path / SKILLS_FILE if path.is_dir() else path
        root = f.parent
        if not f.is_file():
            raise DataError(f"{f}: skills file not found (run `hsr-curate cluster` first)")
        try:
            data = json.loads(f.read_text())
        except json.JSONDecodeError as e:
            raise DataError(f"{f}: not valid JSON ({e.msg} at line {e.lineno})") from e
        check_skills_data(data, f)
        c = root / CENTROIDS_FILE
        try:
            cent = np.load(c, allow_pickle=False) if c.is_file() else None
        except (ValueError, OSError, EOFError) as e:  # not an .npy array (or a pickle, never loaded)
            raise DataError(f"{c}: not a NumPy .npy array of centroids ({e.__class__.__name__})") from e
        if cent is not None and len(cent) != len(data["skills"]):
            raise DataError(f"{c}: {len(cent)} centroids for {len(data['skills'])} skills")
        return cls(data, cent, root)

    def save(self, path: str | Path) -> Path:
        """Write ``skills.json`` and ``centroids.npy`` into ``path`` atomically (file by file)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        with atomic_file(path / CENTROIDS_FILE) as tmp, open(tmp, "wb") as fh:
            np.save(fh, self.centroids)
        write_text_atomic(path / SKILLS_FILE, json.dumps(self.data, indent=2) + "\n")
        return path

    # -- accessors --------------------------------------------------------------------------------
    @property
    def skills(self) -> list[dict]:
        return self.data["skills"]

    @property
    def k(self) -> int:
        return len(self.skills)

    @property
    def names(self) -> list[str]:
        return [s["name"] for s in self.skills]

    @property
    def spec(self) -> FeatureSpec:
        return FeatureSpec.from_dict(self.data.get("features"))

    @property
    def model(self) -> str | None:
        return (self.data.get("embedder") or {}).get("model")

    @property
    def scored(self) -> bool:
        """True only when every skill has a confidence from ``score``."""
        return all(isinstance(s.get("confidence"), dict) and "C" in s["confidence"] for s in self.skills)

    def confidence(self, i: int) -> float:
        """C(s_i) in (0, 1]; 1.0 while unscored (so an unscored plan is ranked by semantics alone)."""
        c = self.skills[int(i)].get("confidence")
        return float(c["C"]) if isinstance(c, dict) and c.get("C") is not None else 1.0

    @property
    def embedder(self):
        if self._embedder is None:
            from hsr_curate.text import get_embedder

            self._embedder = get_embedder(self.model)
        return self._embedder

    @property
    def centroids(self) -> np.ndarray:
        if self._centroids is None:  # recompute from the member instructions
            feats = []
            for s in self.skills:
                members = s.get("instructions") or s.get("examples") or [s["name"]]
                f = featurize(members, self.embedder, self.spec).mean(0)
                feats.append(f / max(np.linalg.norm(f), 1e-12))
            self._centroids = np.stack(feats).astype(np.float32)
        return self._centroids

    # -- use --------------------------------------------------------------------------------------
    def assign(self, texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Nearest skill of each text with ``cluster``'s featurisation: (skill_index[n], cosine[n])."""
        texts = list(texts)
        if not texts:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
        sims = featurize(texts, self.embedder, self.spec) @ self.centroids.T
        idx = np.argmax(sims, axis=1)
        return idx.astype(np.int64), sims[np.arange(len(texts)), idx].astype(np.float32)

    @property
    def definition(self) -> str:
        """What the skill indices mean (each index's name and instructions), hashed: a plan records
        it, so a retrieval whose skills dir was re-clustered since then is refused instead of gating
        subtasks onto whatever skills now carry their old indices. Confidences are left out:
        re-scoring changes a plan's scores, not what its indices point at."""
        from hsr_curate.cache import stable_hash

        return stable_hash(
            [(s["skill_index"], s["name"], sorted(s.get("instructions") or [])) for s in self.skills]
        )

    def check_source(self, prior, episode_skills: Path | None = None) -> None:
        """Refuse a prior these skills were not clustered from (``source.fingerprint``).

        A skills dir from before fingerprints falls back to the episode table: every prior
        episode must have a skill in ``episode_skills`` (when given) and no skill beyond it.
        """
        f = (self.root / SKILLS_FILE) if self.root else Path(SKILLS_FILE)
        src = self.data.get("source") or {}
        recorded = src.get("fingerprint")
        if recorded is not None:
            actual = prior_fingerprint(prior.episodes)
            if recorded != actual:
                made = src.get("repo_id") or src.get("root") or "another prior"
                raise DataError(
                    f"{f}: field 'source.fingerprint' {recorded} does not match the prior {prior.root} "
                    f"({actual}): these skills were clustered from {made}; "
                    "run `hsr-curate cluster` on this prior"
                )
            return
        if episode_skills is not None and episode_skills.is_file():
            import pandas as pd

            have = set(
                pd.read_parquet(episode_skills, columns=["episode_index"])["episode_index"].astype(int)
            )
            want = set(prior.episodes["episode_index"].astype(int))
            if have != want:
                raise DataError(
                    f"{episode_skills}: field 'episode_index' covers {len(have & want)} of the prior's "
                    f"{len(want)} episodes (+{len(have - want)} unknown): clustered from another prior?"
                )

    def with_confidence(self, confidences: dict[int, dict]) -> SkillSet:
        """A copy with ``skills[i]["confidence"]`` set; each value needs the keys of CONFIDENCE_KEYS."""
        data = copy.deepcopy(self.data)
        for i, conf in confidences.items():
            if not 0 <= int(i) < len(data["skills"]):
                raise HsrError(f"confidence for skill {i}: no such skill (k={len(data['skills'])})")
            missing = [k for k in CONFIDENCE_KEYS if k not in conf]
            if missing:
                raise HsrError(f"confidence for skill {i}: missing {', '.join(missing)}")
            data["skills"][int(i)]["confidence"] = {k: conf[k] for k in CONFIDENCE_KEYS}
        out = SkillSet(data, self._centroids, self.root)
        out._embedder = self._embedder
        return out

    def summary(self) -> list[dict]:
        keep = ("skill_index", "name", "n_instructions", "n_episodes", "n_frames", "mean_length", "cohesion")
        return [
            {**{k: s.get(k) for k in keep}, "confidence": self.confidence(i)}
            for i, s in enumerate(self.skills)
        ]


def update_confidence(skills_dir: str | Path, confidences: dict[int, dict]) -> SkillSet:
    """Fill confidences in an existing skills dir in place (atomic per file); returns the new set."""
    ss = SkillSet.load(skills_dir).with_confidence(confidences)
    ss.save(skills_dir)
    return ss
