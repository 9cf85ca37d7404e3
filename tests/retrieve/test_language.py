import numpy as np
import pandas as pd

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
