"""``hsr-curate export``: subsets verified with lerobot; manifest ranges against the source."""

from __future__ import annotations

import json

import hsr_tests_retrieval_fixture as retrieval_fixture  # registered by conftest.py
import pandas as pd
from _helpers import invoke


def test_export_lerobot_verifies_each_subset_in_place(retrieval_out):
    out = retrieval_out["out"]
    before = retrieval_fixture.snapshot(out)
    r = invoke("export", str(out), "--json")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)["subsets"]
    assert (res["lang"]["episodes"], res["lang"]["frames"]) == (4, 80)
    assert (res["rerank"]["episodes"], res["rerank"]["frames"]) == (3, 33)
    assert "observation.images.image" in res["rerank"]["item_keys"]
    assert f"--dataset.root={out / 'd_rerank'}" in res["rerank"]["train"]
    assert "--policy.pretrained_backbone_weights=null" in res["rerank"]["train"]
    assert retrieval_fixture.snapshot(out) == before
    human = invoke("export", str(out))
    assert human.exit_code == 0 and "lerobot-train" in human.stdout


def test_export_lerobot_copies_to_out_and_refuses_overwrite(retrieval_out, tmp_path):
    dest = tmp_path / "handoff"
    r = invoke("export", str(retrieval_out["out"]), "--out", str(dest), "--json")
    assert r.exit_code == 0, r.stderr
    assert (dest / "d_rerank" / "meta" / "info.json").is_file() and (dest / "manifest.parquet").is_file()
    assert json.loads(r.stdout)["subsets"]["rerank"]["root"] == str(dest / "d_rerank")
    again = invoke("export", str(retrieval_out["out"]), "--out", str(dest))
    assert again.exit_code == 2 and "--overwrite" in again.stderr


def test_export_manifest_gives_global_source_ranges(retrieval_out, tmp_path):
    from hsr_curate.data import open_dataset

    dest = tmp_path / "m"
    r = invoke("export", str(retrieval_out["out"]), "--format", "manifest", "--out", str(dest), "--json")
    assert r.exit_code == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["stage"] == "rerank" and res["rows"] == 3 and res["frames"] == 33 and res["global_index"]
    rows = pd.read_parquet(dest / "manifest.parquet")
    eps = open_dataset(retrieval_out["prior"]).episodes.set_index("episode_index")
    start = eps.loc[rows["episode_index"], "from_index"].to_numpy()
    assert (rows["from_index"].to_numpy() == start + rows["from_frame"].to_numpy()).all()
    assert (rows["to_index"].to_numpy() == start + rows["to_frame"].to_numpy()).all()
    assert rows["weight"].tolist() == [w for *_, w in retrieval_fixture.RERANK]
    info = json.loads((dest / "manifest.json").read_text())
    assert info["source"]["repo_id"] == "local/prior" and info["source"]["revision"] == "v3.0"
    assert info["stage"] == "rerank" and info["global_index"] is True

    both = invoke(
        "export",
        str(retrieval_out["out"]),
        "--format",
        "manifest",
        "--out",
        str(tmp_path / "all"),
        "--stage",
        "all",
        "--json",
    )
    assert json.loads(both.stdout)["rows"] == 3 + len(retrieval_fixture.LANG_EPISODES)


def test_export_errors_are_one_line(tmp_path):
    r = invoke("export", str(tmp_path))
    assert r.exit_code == 2 and "retrieval.json" in r.stderr and r.stderr.count("\n") == 1


def test_export_refuses_an_out_that_is_contains_or_is_inside_an_input(tmp_path):
    """export reads the retrieval and the prior it names; ``--out data/prior --overwrite`` used to
    replace the prior with two manifest files, ``--out OUT/d_rerank`` the subset it copies."""
    built = retrieval_fixture.build_retrieval_out(tmp_path / "r")  # private: the old code destroyed it
    out, prior, target = built["out"], built["prior"], built["root"] / "target"
    target.mkdir()
    (target / "keep.txt").write_text("target")
    cases = [
        (prior, "is", prior),
        (target, "is", target),
        (out / "d_rerank", "is", out / "d_rerank"),
        (out / "d_lang" / "x", "is inside", out / "d_lang"),
        (prior / "meta" / "x", "is inside", prior),
        (out, "contains", out / "d_lang"),
        (built["root"], "contains", out / "d_lang"),
    ]
    before = retrieval_fixture.snapshot(built["root"])
    for fmt in ("lerobot", "manifest"):
        for dest, what, inp in cases:
            r = invoke("export", str(out), "--format", fmt, "--out", str(dest), "--overwrite")
            assert r.exit_code == 2, (fmt, dest, r.stdout)
            assert r.stderr == f"error: {dest}: output {what} the input {inp}; choose another --out\n"
    assert retrieval_fixture.snapshot(built["root"]) == before
    default = invoke(
        "export", str(out), "--format", "manifest", "--json"
    )  # OUT/export_manifest stays allowed
    assert default.exit_code == 0, default.stderr
    assert json.loads(default.stdout)["out"] == str(out / "export_manifest")
