"""The candidate pool on a prior whose episodes have no instruction at all."""

from __future__ import annotations

import json

import pytest
from _helpers import invoke
from _retrieve_helpers import fast_cfg


@pytest.fixture(scope="module")
def unlabelled(tmp_path_factory):
    from hsr_curate.data import make_synthetic_dataset

    root = tmp_path_factory.mktemp("unlabelled") / "prior"
    return make_synthetic_dataset(root, n_episodes=6, length=20, tasks=("",), image_shape=None)


def test_cluster_refuses_only_a_prior_without_any_instruction(unlabelled, tmp_path):
    r = invoke("cluster", str(unlabelled), "--out", str(tmp_path / "sk"))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and "none of the 6 episodes has an instruction" in lines[0]
    assert not (tmp_path / "sk").exists()


def test_language_methods_fail_clearly_frame_methods_still_work(unlabelled, synth, tmp_path):
    from hsr_curate.errors import HsrError
    from hsr_curate.retrieve.pipeline import retrieve

    with pytest.raises(HsrError, match="no candidate episode has an instruction"):
        retrieve(unlabelled, synth["target"], tmp_path / "hsr", fast_cfg(), plan=synth["plan"])
    assert not (tmp_path / "hsr").exists()
    res = retrieve(unlabelled, synth["target"], tmp_path / "br", fast_cfg(method="br", no_copy=True))
    task = res.tasks[0]
    assert task["candidates"]["without_instruction"] == 6 and task["candidates"]["language_episodes"] == 0
    assert task["stages"]["br"]["without_instruction"] == task["stages"]["br"]["episodes"] > 0
    card = (tmp_path / "br" / "README.d_lang.md").read_text()
    assert "This method does not read" in card
    assert json.loads((tmp_path / "br" / "retrieval.json").read_text())["candidates"]["failed"] is None
