"""Skill discovery over instructions (HSR §IV-A, first half): featurise, K-means, name, describe.

Pure functions over lists of instructions; reading the prior and writing artifacts is in
:mod:`hsr_curate.skills.stage`.

With ``skill`` features K-means runs over distinct *action texts* (an instruction with its objects
masked, see :mod:`hsr_curate.skills.parse`), not distinct instructions: otherwise the many
paraphrases of pick-and-place dominate the objective and K-means spends its clusters splitting them
while merging rare skills such as turn on / turn off. Every instruction is then assigned to its
nearest centroid with its own features, which is exactly what :meth:`SkillSet.assign` does for
unseen text. ``plain`` (the paper's variant) clusters distinct instructions.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hsr_curate.config import ClusterConfig, config_default
from hsr_curate.errors import HsrError
from hsr_curate.skills.features import FeatureSpec, featurize
from hsr_curate.skills.parse import action_text


@dataclass
class Clustering:
    """The outcome of :func:`cluster_instructions`; arrays are aligned with ``instructions``."""

    instructions: list[str]
    features: np.ndarray  # [n, d] unit rows
    labels: np.ndarray  # [n] skill index
    similarity: np.ndarray  # [n] cosine to the skill centroid
    centroids: np.ndarray  # [k, d] unit rows
    spec: FeatureSpec
    k: int
    k_curve: list[dict] = field(default_factory=list)  # [{k, silhouette}] when K was chosen


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)).astype(np.float32)


#: up to this many points sklearn's k-means++ (on the benchmark and LIBERO-90 sets: lower SSE and
#: steadier ARI than faiss' random init); above it faiss (8x faster at 10k x 384 here)
SKLEARN_MAX_POINTS = 2_000


_SEED, _RESTARTS = config_default(ClusterConfig, "seed"), config_default(ClusterConfig, "restarts")


def kmeans(
    x: np.ndarray, k: int, seed: int = _SEED, restarts: int = _RESTARTS, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """K-means on unit vectors (``restarts`` runs, best kept); labels renumbered canonically.

    Clusters are numbered by decreasing total weight, then by their first member, so the same
    input and seed always give the same skill ids.
    """
    x = np.ascontiguousarray(x, dtype=np.float32)
    n, d = x.shape
    if k > n:
        raise HsrError(f"k={k} is more than the {n} distinct points to cluster")
    w = None if weights is None else np.ascontiguousarray(weights, dtype=np.float32)
    if n <= SKLEARN_MAX_POINTS:
        from sklearn.cluster import KMeans

        km = KMeans(k, n_init=max(restarts, 1), random_state=seed).fit(x, sample_weight=w)
        cent = _unit(km.cluster_centers_)
    else:
        import faiss

        km = faiss.Kmeans(
            d, k, niter=50, nredo=max(restarts, 1), seed=seed, spherical=True, verbose=False,
            min_points_per_centroid=1, max_points_per_centroid=1 << 20,
        )  # fmt: skip
        km.train(x, weights=w)
        cent = _unit(km.centroids.reshape(k, d))
    labels = np.argmax(x @ cent.T, axis=1)
    wt = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    mass = np.bincount(labels, weights=wt, minlength=k)
    first = np.array([np.flatnonzero(labels == j)[0] if (labels == j).any() else n for j in range(k)])
    order = sorted(range(k), key=lambda j: (-mass[j], first[j]))
    remap = np.empty(k, dtype=np.int64)
    remap[order] = np.arange(k)
    return remap[labels], cent[order]


def choose_k(
    x: np.ndarray,
    k_range: tuple[int, int],
    seed: int = _SEED,
    restarts: int = _RESTARTS,
    weights: np.ndarray | None = None,
) -> tuple[int, list[dict]]:
    """K with the best cosine silhouette over ``k_range`` (inclusive), and the whole curve."""
    from sklearn.metrics import silhouette_score

    lo, hi = k_range
    hi = min(hi, len(x) - 1)
    if lo < 2 or hi < lo:
        raise HsrError(f"k_range {list(k_range)}: needs 2 <= low <= high < {len(x)} distinct points")
    curve = []
    for k in range(lo, hi + 1):
        labels, _ = kmeans(x, k, seed, restarts, weights)
        s = silhouette_score(x, labels, metric="cosine") if len(set(labels)) > 1 else -1.0
        curve.append({"k": k, "silhouette": round(float(s), 4)})
    best = max(curve, key=lambda c: (c["silhouette"], -c["k"]))
    return int(best["k"]), curve


def cluster_keys(instructions: Sequence[str], spec: FeatureSpec) -> list[str]:
    """What K-means sees as one point: the action text (``skill``) or the instruction (``plain``)."""
    return [action_text(t) if spec.kind == "skill" else t for t in instructions]


def cluster_instructions(
    instructions: Sequence[str],
    embedder,
    spec: FeatureSpec | None = None,
    k: int | str = config_default(ClusterConfig, "k"),
    seed: int = _SEED,
    restarts: int = _RESTARTS,
    episode_counts: Sequence[int] | None = None,
    weight_by_episodes: bool = config_default(ClusterConfig, "weight_by_episodes"),
    k_range: tuple[int, int] = config_default(ClusterConfig, "k_range"),
) -> Clustering:
    """Cluster distinct instructions into ``k`` skills (``k="auto"``: best silhouette)."""
    spec = spec or FeatureSpec()
    instructions = list(dict.fromkeys(instructions))
    if not instructions:
        raise HsrError("no instructions to cluster")
    counts = (
        np.ones(len(instructions)) if episode_counts is None else np.asarray(episode_counts, dtype=np.float64)
    )
    feats = featurize(instructions, embedder, spec)
    keys = cluster_keys(instructions, spec)
    uniq = list(dict.fromkeys(keys))
    idx = _index(keys, uniq)
    pts = np.zeros((len(uniq), feats.shape[1]), dtype=np.float64)
    np.add.at(pts, idx, feats)  # a key's point: the mean feature of its instructions
    pts = _unit(pts)
    weights = np.bincount(idx, weights=counts, minlength=len(uniq)) if weight_by_episodes else None
    what = (
        "distinct action texts (features=skill; try --features plain)"
        if spec.kind == "skill"
        else ("distinct instructions")
    )
    curve: list[dict] = []
    if k == "auto":
        k, curve = choose_k(pts, k_range, seed, restarts, weights)
    k = int(k)
    if k < 1:
        raise HsrError(f"k={k}: must be at least 1")
    if k > len(uniq):
        raise HsrError(f"k={k} is more than the {len(uniq)} {what}; lower --k")
    _, cent = kmeans(pts, k, seed, restarts, weights)
    sims = feats @ cent.T
    labels = np.argmax(sims, axis=1)
    return Clustering(
        instructions=instructions,
        features=feats,
        labels=labels,
        similarity=sims[np.arange(len(labels)), labels],
        centroids=cent,
        spec=spec,
        k=k,
        k_curve=curve,
    )


def _index(keys: list[str], uniq: list[str]) -> np.ndarray:
    pos = {u: i for i, u in enumerate(uniq)}
    return np.array([pos[kk] for kk in keys])


def skill_name(members: Sequence[str], weights: Sequence[float] | None = None) -> str:
    """What the members do: the action most of them share, objects shown as "…".

    Takes the action (one clause's action text, e.g. "turn on stove", "put … in …") found in the
    most members; over each member's clause of that shape it keeps a word 3 in 4 share, writes two
    that together cover most as "a/b" ("turn on/off stove", "put … in/on …"), hides the rest as "…".
    "+ …" marks a skill whose members mostly do more than that one action.
    """
    w = list(weights) if weights is not None else [1.0] * len(members)
    per_member = [
        [c.replace("something", "…").split() for c in action_text(m).split(" and ")] for m in members
    ]
    cover: Counter[tuple[str, ...]] = Counter()
    for clauses, wi in zip(per_member, w, strict=True):
        for c in {tuple(c) for c in clauses}:
            cover[c] += wi
    if not cover:
        return ""
    modal = min(cover.items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0]))[0]
    same = []  # per member, its clause closest to the modal one (same shape, most words in common)
    for clauses, wi in zip(per_member, w, strict=True):
        fits = [c for c in clauses if len(c) == len(modal)]
        if fits:
            same.append((max(fits, key=lambda c: sum(a == b for a, b in zip(c, modal, strict=True))), wi))
    total = sum(wi for _, wi in same)
    words: list[str] = []
    for pos in range(len(modal)):
        tally: Counter[str] = Counter()
        for c, wi in same:
            tally[c[pos]] += wi
        top = sorted(tally.items(), key=lambda kv: (-kv[1], kv[0]))
        if top[0][1] >= 0.75 * total:
            word = top[0][0]
        elif len(top) > 1 and top[0][1] + top[1][1] >= 0.8 * total and "…" not in (top[0][0], top[1][0]):
            word = f"{top[0][0]}/{top[1][0]}"
        else:
            word = "…"
        if not (word == "…" and words and words[-1] == "…"):
            words.append(word)
    compound = sum(wi for clauses, wi in zip(per_member, w, strict=True) if len(clauses) > 1)
    return " ".join(words) + (" + …" if compound > 0.5 * sum(w) else "")


#: members are listed nearest-to-centroid first at this many decimals, equal ones in instruction
#: order. Two instructions equally near their centroid (as in a skill of two equally weighted
#: members) differ only in the float rounding of the CPU's BLAS kernels, and that rounding must
#: not pick the skill's examples (it did: the golden ``skills.json`` changed with the CPU)
SIMILARITY_DECIMALS = 4


def describe(
    clustering: Clustering,
    episodes_per_instruction: dict[str, int] | None = None,
    frames_per_instruction: dict[str, int] | None = None,
    n_examples: int = 5,
) -> list[dict]:
    """The per-skill table of ``skills.json`` (``confidence`` null until ``score`` fills it)."""
    eps = episodes_per_instruction or {}
    frames = frames_per_instruction or {}
    rows = []
    for j in range(clustering.k):
        mem = np.flatnonzero(clustering.labels == j)
        order = mem[np.lexsort((mem, -np.round(clustering.similarity[mem], SIMILARITY_DECIMALS)))]
        texts = [clustering.instructions[i] for i in order]
        n_ep = int(sum(eps.get(t, 0) for t in texts))
        n_fr = int(sum(frames.get(t, 0) for t in texts))
        rows.append(
            {
                "skill_index": j,
                "name": skill_name(texts, [max(eps.get(t, 1), 1) for t in texts]) if texts else f"skill {j}",
                "n_instructions": len(texts),
                "n_episodes": n_ep,
                "n_frames": n_fr,
                "mean_length": round(n_fr / n_ep, 2) if n_ep else 0.0,
                "examples": texts[:n_examples],
                "instructions": texts,
                "cohesion": round(float(clustering.similarity[mem].mean()), 4) if len(mem) else 0.0,
                "confidence": None,
            }
        )
    _dedupe_names(rows)
    return rows


def _dedupe_names(rows: list[dict]) -> None:
    """Two skills with the same name get their nearest-to-centroid example as a suffix."""
    seen = Counter(r["name"] for r in rows)
    for r in rows:
        if seen[r["name"]] > 1 and r["examples"]:
            ex = r["examples"][0]
            r["name"] = f"{r['name']} ({ex[:40]}{'…' if len(ex) > 40 else ''})"
