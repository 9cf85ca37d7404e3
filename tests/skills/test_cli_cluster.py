import json
from dataclasses import fields

import pytest

from hsr_curate.cli import main
from hsr_curate.skills.stage import ClusterResult


def _run(capsys, args):
    with pytest.raises(SystemExit) as e:
        main(args)
    cap = capsys.readouterr()
    return e.value.code, cap.out, cap.err


def test_cluster_json_and_overwrite(capsys, tmp_path, small_prior, monkeypatch, embedder):
    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "skills"
    main(["cluster", str(small_prior), "--k", "10", "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert list(summary) == [f.name for f in fields(ClusterResult)]  # --json is the stage's result
    assert summary["out"] == str(out) and summary["plot"] is None and summary["materialized"] is None
    assert summary["k"] == 10 and len(summary["skills"]) == 10
    assert all(len(s["examples"]) <= 5 for s in summary["skills"])
    code, _, err = _run(capsys, ["cluster", str(small_prior), "--k", "10", "--out", str(out)])
    assert code == 2 and "--overwrite" in err


def test_cluster_bad_input(capsys, tmp_path, small_prior):
    code, _, err = _run(capsys, ["cluster", str(small_prior), "--k", "500", "--out", str(tmp_path / "a")])
    assert code == 2 and "k=500" in err
    code, _, err = _run(
        capsys, ["cluster", str(small_prior), "--out", str(tmp_path / "b"), "--model", str(tmp_path / "nope")]
    )
    assert code == 2 and "does not exist" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_materialize_writes_a_copy(tmp_path, small_prior):
    import pyarrow.parquet as pq

    from hsr_curate.config import ClusterConfig
    from hsr_curate.data import open_dataset
    from hsr_curate.skills.stage import run_cluster

    before = sorted(p.name for p in (small_prior / "meta").iterdir())
    s = run_cluster(small_prior, tmp_path / "sk", ClusterConfig(k=8), materialize=tmp_path / "mat")
    src = open_dataset(s.materialized)
    assert src.features["skill_index"]["dtype"] == "int64"
    assert (src.root / "meta" / "skills.json").exists() and "skill_index" in (
        src.root / "README.md"
    ).read_text()
    ep = pq.read_table(tmp_path / "sk" / "episode_skills.parquet").to_pandas().set_index("episode_index")
    table = pq.read_table(next((src.root / "data").glob("*/*.parquet"))).to_pandas()
    for e, g in table.groupby("episode_index"):
        assert (g["skill_index"] == ep.loc[e, "skill_index"]).all()
    assert sorted(p.name for p in (small_prior / "meta").iterdir()) == before  # source untouched


def test_k_auto_from_config_and_weighting(capsys, tmp_path, small_prior):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("cluster:\n  k: auto\n  k_range: [3, 8]\n  weight_by_episodes: true\n  restarts: 2\n")
    main(["cluster", str(small_prior), "--config", str(cfg), "--out", str(tmp_path / "s"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    curve = summary["k_selection"]["curve"]
    assert summary["k_selection"]["method"] == "silhouette" and [c["k"] for c in curve] == list(range(3, 9))
    assert summary["k"] == max(curve, key=lambda c: c["silhouette"])["k"]
    data = json.loads((tmp_path / "s" / "skills.json").read_text())
    assert data["config"]["weight_by_episodes"] is True and data["config"]["restarts"] == 2


def test_on_the_generated_benchmark_prior(request, tmp_path):
    """On the session's generated sim prior (tests/conftest.py), skills follow the true skill labels."""
    try:
        prior = request.getfixturevalue("sim_prior")
    except pytest.FixtureLookupError:
        pytest.skip("no sim_prior fixture in this checkout")
    import pandas as pd
    from sklearn.metrics import adjusted_rand_score

    from hsr_curate.config import ClusterConfig
    from hsr_curate.data import open_dataset
    from hsr_curate.skills.stage import run_cluster

    src = open_dataset(prior)
    truth = {t["instruction"]: t["skills"][0] for t in src.extra_meta("hsr_sim.json")["tasks"]}
    ari = {}
    for kind in ("skill", "plain"):
        run_cluster(prior, tmp_path / kind, ClusterConfig(k=10, features=kind))
        ep = pd.read_parquet(tmp_path / kind / "episode_skills.parquet").merge(
            src.episodes, on="episode_index"
        )
        ari[kind] = adjusted_rand_score(ep["task"].map(truth), ep["skill_index"])
    assert ari["skill"] > 0.5 and ari["skill"] > ari["plain"] + 0.2, ari
