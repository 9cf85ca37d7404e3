"""Results unchanged: fresh ``cluster`` + ``retrieve`` outputs equal the committed golden files.

``make_golden.py`` wrote ``data/`` from a tiny fixed prior (every retrieval method, rules-planner
plans). Here the same runs are redone and compared: selections (episode, frame range, stage,
subtask, names, sizes) exactly; floats to ``rtol`` 1e-4, since CI runs on another CPU whose
kernels differ in the last bits. A change that is meant to change results regenerates the files
with ``make_golden.py`` and says so in its commit.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from make_golden import DATA, generate, golden_files  # noqa: E402

RTOL = 1e-4
GOLDEN = sorted(str(p.relative_to(DATA)) for p in DATA.rglob("*") if p.suffix in (".json", ".parquet"))
#: machine-specific values in skills.json: where the prior was written
SKIP = {("source", "root")}


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> dict[str, Path]:
    return golden_files(generate(tmp_path_factory.mktemp("golden")))


def test_every_method_and_task_has_a_golden_file(fresh):
    assert len(GOLDEN) >= 19
    assert sorted(fresh) == GOLDEN


def _same(want, got, where: tuple = ()) -> None:
    """Recursive equality: floats to RTOL, everything else exact."""
    if where in SKIP:
        return
    at = ".".join(map(str, where)) or "<root>"
    if isinstance(want, float) or isinstance(got, float):
        assert isinstance(got, int | float) and math.isclose(want, got, rel_tol=RTOL, abs_tol=1e-9), (
            f"{at}: {got} != {want}"
        )
    elif isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), (
            f"{at}: keys {sorted(got)} != {sorted(want)}"
        )
        for k in want:
            _same(want[k], got[k], (*where, k))
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{at}: length {len(got)} != {len(want)}"
        for i, (w, g) in enumerate(zip(want, got, strict=True)):
            _same(w, g, (*where, i))
    else:
        assert got == want, f"{at}: {got!r} != {want!r}"


def _same_frame(want: pd.DataFrame, got: pd.DataFrame, name: str) -> None:
    """Every golden column, in order, with the same values; a column added later is allowed
    (the manifest schema is additive), a column dropped or renamed is not."""
    assert [c for c in got.columns if c in want.columns] == list(want.columns), name
    assert len(got) == len(want), f"{name}: {len(got)} rows != {len(want)}"
    for c in want.columns:
        w, g = want[c], got[c]
        if pd.api.types.is_float_dtype(w):
            np.testing.assert_allclose(
                g.to_numpy(float), w.to_numpy(float), rtol=RTOL, atol=1e-9, err_msg=f"{name}:{c}"
            )
        else:
            assert str(g.dtype) == str(w.dtype), f"{name}:{c} dtype {g.dtype} != {w.dtype}"
            assert g.astype(str).tolist() == w.astype(str).tolist(), f"{name}:{c} differs"


@pytest.mark.parametrize("name", GOLDEN)
def test_output_equals_golden(fresh, name):
    got = fresh[name]
    if name.endswith(".json"):
        _same(json.loads((DATA / name).read_text()), json.loads(got.read_text()))
    else:
        _same_frame(pd.read_parquet(DATA / name), pd.read_parquet(got), name)


#: what each method's ``score`` is, per retrieval set (manifest ``stage``;
#: hsr_curate.retrieve.base.SCORE_KINDS)
SCORE_KIND = {
    "hsr": {"lang": "cosine", "rerank": "neg_l2"},
    "language": {"lang": "cosine"},
    "random": {"random": "none"},
    "all": {"all": "none"},
    "br": {"br": "neg_l2"},
    "flow": {"flow": "neg_l2"},
    "iwr": {"iwr": "log_weight"},
    "strap": {"strap": "neg_dtw"},
    "strap-images": {"strap": "neg_dtw"},
}


@pytest.mark.parametrize("method", sorted(SCORE_KIND))
def test_manifest_names_what_its_score_is(fresh, method):
    manifests = [p for n, p in fresh.items() if n.startswith(f"{method}/")]
    assert manifests
    for m in manifests:
        df = pd.read_parquet(m)
        kinds = df.groupby("stage")["score_kind"].unique().to_dict()
        assert {s: list(k) for s, k in kinds.items()} == {s: [k] for s, k in SCORE_KIND[method].items()}, m
        assert df.loc[df["score_kind"] == "none", "score"].isna().all()
        assert df.loc[df["score_kind"] != "none", "score"].notna().all()
