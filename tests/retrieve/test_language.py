import zlib

import numpy as np
import pandas as pd
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.retrieve.language import language_stage


class FakeEmbedder:
    """One-hot per keyword, so similarities are known exactly."""

    words = ("drawer", "block", "stove", "mug")

    def embed(self, texts):
        out = np.zeros((len(texts), len(self.words) + 1), np.float32)
        for i, t in enumerate(texts):
            for j, w in enumerate(self.words):
                out[i, j] = float(w in t)
            out[i, -1] = 0.01
        return out / np.linalg.norm(out, axis=1, keepdims=True)


def _episodes():
    tasks = ["open the drawer", "pick the block", "stove on", "push mug"] * 3
    return pd.DataFrame({"episode_index": range(12), "task": tasks, "length": [10] * 12})


def test_union_with_attribution():
    eps = _episodes()
    df, per_q = language_stage(eps, ["open drawer", "grab block"], top=3, embedder=FakeEmbedder())
    assert sorted(df.episode_index) == [0, 1, 4, 5, 8, 9]
    assert set(df[df.subtask == 0].episode_index) == {0, 4, 8}
    assert all(q["matched"] for q in per_q)


def test_query_matching_nothing_is_skipped(capsys):
    eps = _episodes()
    df, per_q = language_stage(eps, ["open drawer", "juggle torches"], top=0.25, embedder=FakeEmbedder())
    assert set(df.episode_index) == {0, 4, 8}
    assert per_q[1]["matched"] is False and per_q[1]["episodes"] == 0
    assert "matches nothing" in capsys.readouterr().err


def test_overlap_lists_all_subtasks():
    eps = pd.DataFrame({"episode_index": [0, 1], "task": ["drawer block", "stove"], "length": [5, 5]})
    df, _ = language_stage(eps, ["drawer", "block"], top=0.5, embedder=FakeEmbedder())
    assert df.episode_index.tolist() == [0]
    assert df.subtasks.tolist() == ["0,1"]


def test_skill_gate_keeps_only_the_subtask_skill():
    eps = _episodes()
    gate = (eps["episode_index"] % 4 == 1).to_numpy()  # the "block" skill only
    df, per_q = language_stage(eps, ["open drawer block"], top=6, embedder=FakeEmbedder(), gates=[gate])
    assert set(df.episode_index) == {1, 5, 9}  # fewer than M: the skill has only three episodes
    assert per_q[0]["skill_gated"] and per_q[0]["episodes"] == 3


def test_an_episode_scores_its_best_variant_and_counts_once():
    eps = pd.DataFrame(
        {
            "episode_index": [0, 1, 2, 3],
            "task": ["", "tidy up", "stove on", "push mug"],
            "variants": [[], ["tidy up", "open the drawer", "drawer again"], ["stove on"], ["push mug"]],
            "length": [5, 5, 5, 5],
        }
    )
    df, per_q = language_stage(eps, ["open drawer"], top=2, embedder=FakeEmbedder())
    assert df["episode_index"].tolist()[0] == 1 and df["score"].iloc[0] > 0.99  # via its second variant
    assert df["episode_index"].is_unique and 0 not in set(df["episode_index"])  # no text: never ranked
    assert per_q[0]["episodes"] == 2


def test_variants_top_m_is_exact_against_brute_force():
    rng = np.random.default_rng(0)
    words = FakeEmbedder.words
    variants = [[" ".join(rng.choice(words, 2)) for _ in range(rng.integers(1, 4))] for _ in range(40)]
    eps = pd.DataFrame({"episode_index": range(40), "variants": variants, "length": 3, "task": "x"})
    emb = FakeEmbedder()
    q = emb.embed(["stove mug"])[0]
    best = np.array([max(float(emb.embed([v])[0] @ q) for v in vs) for vs in variants])
    df, _ = language_stage(eps, ["stove mug"], top=7, embedder=emb, min_similarity=0.0)
    assert len(df) == 7
    assert np.sort(df["score"].to_numpy())[::-1] == pytest.approx(np.sort(best)[::-1][:7], abs=1e-6)


def test_no_instruction_at_all_is_an_error():
    eps = pd.DataFrame({"episode_index": [0], "task": [""], "length": [3]})
    with pytest.raises(HsrError, match="no candidate prior episode has an instruction"):
        language_stage(eps, ["open drawer"], top=1, embedder=FakeEmbedder())


class DenseEmbedder:
    """A fixed random 384-d unit vector per string (MiniLM-like: dot products round in the last bits)."""

    def embed(self, texts):
        vecs = [np.random.default_rng(zlib.crc32(t.encode())).standard_normal(384) for t in texts]
        out = np.stack(vecs).astype(np.float32)
        return out / np.linalg.norm(out, axis=1, keepdims=True)


@pytest.mark.parametrize("gated", [False, True], ids=["faiss", "skill-gated"])
def test_episodes_sharing_an_instruction_rank_in_episode_order(gated):
    """Top M cut inside a block of equal scores (one instruction, many demos: every LIBERO-style
    prior): the earliest episodes are kept, on any CPU. Each distinct string is scored once, so
    equal instructions have bit-identical scores whatever the BLAS kernel or faiss heap order."""
    names = [f"task {i}" for i in range(40)]
    tasks = [names[i % 40] for i in range(400)]  # 10 demos per instruction, interleaved
    eps = pd.DataFrame({"episode_index": range(1000, 1400), "task": tasks, "length": 4})
    emb = DenseEmbedder()
    query = "do task 7 please"
    sims = emb.embed(names) @ emb.embed([query])[0]
    order = np.argsort(-sims, kind="stable")
    gate = [np.ones(len(eps), bool)] if gated else None
    df, _ = language_stage(eps, [query], top=25, embedder=emb, gates=gate, min_similarity=-1.0)
    # the two best instructions' 20 demos, then the first 5 demos of the third best
    third = [1000 + i for i in range(400) if tasks[i] == names[order[2]]][:5]
    want = {1000 + i for i in range(400) if tasks[i] in (names[order[0]], names[order[1]])} | set(third)
    assert set(df["episode_index"]) == want
    assert df.groupby("score").size().sort_index().tolist()[-3:] == [5, 10, 10]  # three exact score values
