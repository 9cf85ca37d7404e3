import numpy as np
import pandas as pd
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.retrieve.frames import frame_rows, keep_count, resolve_count, top_k


def test_resolve_count_fraction_and_count():
    assert resolve_count(0.1, 95) == 10
    assert resolve_count(1.0, 7) == 7
    assert resolve_count(3, 10) == 3
    assert resolve_count(50, 10) == 10
    assert resolve_count(0.001, 10) == 1


def test_keep_count_zero_is_an_error():
    assert keep_count(0.3, 100) == 30
    with pytest.raises(HsrError, match="keeps zero frames"):
        keep_count(0.001, 100)


def test_top_k_is_deterministic():
    s = np.array([0.1, 0.9, 0.5, 0.9, -1.0])
    assert top_k(s, 2).tolist() == [1, 3]
    assert top_k(s, 10).tolist() == [0, 1, 2, 3, 4]


def test_frame_rows_contiguous_runs_and_mean_scores():
    ep = np.array([3, 3, 3, 1, 1, 3])
    fr = np.array([5, 6, 7, 0, 2, 9])
    sc = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    df = frame_rows(ep, fr, sc, "rerank", subtask=np.array([0, 0, 0, 1, 1, 0]), weight=sc * 2)
    got = list(zip(df.episode_index, df.from_frame, df.to_frame, strict=True))
    assert got == [(1, 0, 1), (1, 2, 3), (3, 5, 8), (3, 9, 10)]
    assert df.score.tolist() == [4.0, 5.0, 2.0, 6.0]
    assert df.weight.tolist() == [8.0, 10.0, 4.0, 12.0]
    assert df.subtask.tolist() == [1, 1, 0, 0]


def test_finish_rows_refuses_a_score_without_its_kind():
    from types import SimpleNamespace

    import pandas as pd

    from hsr_curate.retrieve.base import finish_rows

    ctx = SimpleNamespace(
        prior=SimpleNamespace(repo_id="local/p", revision=None),
        prior_episodes=pd.DataFrame({"episode_index": [0, 1], "task": ["a", "b"]}),
    )
    rows = frame_rows(np.array([0, 0, 1]), np.array([0, 1, 4]), np.array([0.5, 0.7, 0.1]), "lang")
    with pytest.raises(HsrError, match="score_kind"):
        finish_rows(rows, ctx, [])
    rows = frame_rows(
        np.array([0, 0, 1]), np.array([0, 1, 4]), np.array([0.5, 0.7, 0.1]), "lang", score_kind="neg_l2"
    )
    assert finish_rows(rows, ctx, [])["score_kind"].tolist() == ["neg_l2", "neg_l2"]


def test_retrieval_sets_are_ordered_and_each_has_a_subset_dir():
    from hsr_curate.data.manifest import subset_dir
    from hsr_curate.retrieve.base import Selection

    assert Selection(pd.DataFrame({"stage": ["rerank", "lang", "lang"]})).retrieval_sets == ["lang", "rerank"]
    assert Selection(pd.DataFrame({"stage": ["iwr"]})).retrieval_sets == ["iwr"]
    # a single set goes where train reads a single-set method's data, as `lang` always did
    assert {subset_dir(s) for s in ("lang", "br", "iwr", "strap", "flow", "random", "all")} == {"d_lang"}
    assert subset_dir("rerank") == "d_rerank" and subset_dir("nonsense") is None
    with pytest.raises(ValueError, match="RETRIEVAL_SETS"):
        _ = Selection(pd.DataFrame({"stage": ["typo"]})).retrieval_sets
