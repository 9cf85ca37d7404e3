"""An ``--out`` inside an input is refused for every verb that names its inputs (fsutil.check_not_input).

``--overwrite`` of ``retrieved/d_lang`` used to replace the subset train had just read, and
``cluster data/prior --out data/prior/meta/skills`` wrote into the dataset; stages never edit inputs.
"""

from __future__ import annotations

import pytest
from _helpers import invoke


@pytest.fixture(scope="module")
def tiny_prior(tmp_path_factory):
    from hsr_curate.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("p") / "prior", n_episodes=4, length=12)


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_train_refuses_an_out_inside_the_retrieval(tiny_prior, tmp_path):
    retrieved = tmp_path / "retrieved"
    (retrieved / "d_lang").mkdir(parents=True)
    (retrieved / "d_lang" / "keep.txt").write_text("subset")
    out = retrieved / "d_lang"
    r = invoke(
        "train", "--target", str(tiny_prior), "--retrieved", str(retrieved), "--out", str(out), "--overwrite"
    )
    assert r.exit_code == 2
    assert r.stderr == f"error: {out}: output is inside the input {retrieved}; choose another --out\n"
    assert _files(retrieved) == ["d_lang", "d_lang/keep.txt"]


def test_cluster_refuses_an_out_inside_the_prior(tiny_prior):
    before = _files(tiny_prior)
    out = tiny_prior / "meta" / "skills"
    r = invoke("cluster", str(tiny_prior), "--k", "2", "--out", str(out))
    assert r.exit_code == 2
    last = r.stderr.strip().splitlines()[-1]  # after the embedder's progress bar
    assert last == f"error: {out}: output is inside the input {tiny_prior}; choose another --out"
    assert _files(tiny_prior) == before
