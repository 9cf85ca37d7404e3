import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from hsr_curate.errors import HsrError
from hsr_curate.skills.cluster import cluster_instructions, describe, kmeans, skill_name
from hsr_curate.skills.features import FeatureSpec


def _labels(suite):
    return {t.instruction: t.skills[0] for t in suite}


def test_skill_features_beat_plain_on_benchmark_labels(embedder):
    from hsr_curate.sim.tasks import get_suite

    truth = _labels(get_suite("prior"))
    texts = list(truth)
    k = len(set(truth.values()))
    ari = {}
    for kind in ("skill", "plain"):
        c = cluster_instructions(texts, embedder, FeatureSpec(kind=kind), k=k, seed=0)
        ari[kind] = adjusted_rand_score([truth[t] for t in c.instructions], c.labels)
    assert ari["skill"] > ari["plain"] + 0.2, ari


def test_skill_features_beat_plain_on_unseen_libero90(embedder, libero90):
    truth = {r["instruction"]: r["skill"] for r in libero90}
    k = len(set(truth.values()))
    ari = {}
    for kind in ("skill", "plain"):
        c = cluster_instructions(list(truth), embedder, FeatureSpec(kind=kind), k=k, seed=0)
        ari[kind] = adjusted_rand_score([truth[t] for t in c.instructions], c.labels)
    assert ari["skill"] > ari["plain"] + 0.2, ari


def test_libero90_names_read_as_skills(embedder, libero90):
    c = cluster_instructions([r["instruction"] for r in libero90], embedder, k=10, seed=0)
    names = [r["name"] for r in describe(c)]
    joined = " | ".join(names)
    for expected in (
        "close drawer",
        "open drawer",
        "stack … on",
        "turn on stove",
        "turn off stove",
        "close microwave",
        "put … in",
        "open microwave",
    ):
        assert expected in joined, joined
    # antonyms are never mixed into one unnamed blob: the turn-on/off skill says so in its name
    assert not any(n.startswith("…") for n in names)


def test_deterministic_per_seed(embedder, prior_instructions):
    a = cluster_instructions(prior_instructions, embedder, k=6, seed=3)
    b = cluster_instructions(prior_instructions, embedder, k=6, seed=3)
    assert np.array_equal(a.labels, b.labels)
    assert np.allclose(a.centroids, b.centroids)


@pytest.mark.parametrize("backend_limit", [2_000, 0], ids=["sklearn", "faiss"])
def test_kmeans_ids_ordered_by_mass(backend_limit, monkeypatch):
    import hsr_curate.skills.cluster as cl

    monkeypatch.setattr(cl, "SKLEARN_MAX_POINTS", backend_limit)
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [rng.normal(0, 0.01, (5, 4)) + [1, 0, 0, 0], rng.normal(0, 0.01, (2, 4)) + [0, 1, 0, 0]]
    )
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    labels, cent = kmeans(x.astype(np.float32), 2, seed=0, restarts=2)
    assert labels.tolist() == [0] * 5 + [1] * 2 and cent.shape == (2, 4)


def test_k_auto_reports_a_silhouette_curve(embedder, prior_instructions):
    c = cluster_instructions(prior_instructions, embedder, k="auto", k_range=(3, 9))
    assert [p["k"] for p in c.k_curve] == list(range(3, 10))
    assert c.k == max(c.k_curve, key=lambda p: p["silhouette"])["k"]


def test_bad_inputs(embedder):
    with pytest.raises(HsrError, match="more than the 2 distinct"):
        cluster_instructions(["open the drawer", "close the drawer"], embedder, k=3)
    with pytest.raises(HsrError, match="empty task string"):
        cluster_instructions(["open the drawer", "  "], embedder, k=1)


def test_skill_name_merges_shared_words():
    assert skill_name(["turn on the stove"] * 3 + ["turn off the stove"]) == "turn on stove"
    assert skill_name(["turn on the stove", "switch off the stove"]) == "turn off/on stove"
    assert skill_name(["put the bowl in the basket", "put the mug on the plate"]) == "put … in/on …"


def test_members_equally_near_the_centroid_list_in_instruction_order(embedder):
    """A two-member skill's members are equally near its centroid; which one the CPU's float
    rounding puts ahead must not decide the examples (the golden skills.json moved with the CPU)."""
    texts = ["nudge the pot to the left side", "nudge the tomato sauce to the back side", "open the drawer"]
    c = cluster_instructions(texts, embedder, k=2, seed=0)
    pair = np.flatnonzero(c.labels == c.labels[0])
    assert len(pair) == 2 and abs(c.similarity[pair[0]] - c.similarity[pair[1]]) < 1e-5
    for eps in (3e-8, -3e-8):  # the rounding of one CPU, then of another
        c.similarity[pair[0]] = c.similarity[pair[1]] + eps
        row = describe(c)[int(c.labels[0])]
        assert row["examples"][:2] == texts[:2] and row["instructions"][:2] == texts[:2]
    c.similarity[pair[0]] = c.similarity[pair[1]] - 0.01  # a real difference still orders them
    assert describe(c)[int(c.labels[0])]["examples"][:2] == texts[1::-1]
