"""The ray engine equals the local one: same latents, same top-k, same manifests, same skills.

A local Ray cluster is started in-process once (``ray.init(num_cpus=2)``); every comparison runs
the same stage on both engines over a generated prior and asserts exact equality.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _helpers import FlakyJob

from hsr_curate.config import ClusterConfig, EmbedderConfig, EngineConfig, RetrieveConfig
from hsr_curate.data import open_dataset
from hsr_curate.errors import DataError, HsrError
from hsr_curate.scale.engine import LocalEngine, RayEngine, get_engine
from hsr_curate.scale.jobs import PriorShards, ShardedEmbedder, merge_top_k, stable_top
from hsr_curate.scale.shards import plan_shards, read_shard, source_urls
from hsr_curate.scale.store import ShardStore, read_latents

ray = pytest.importorskip("ray")

SHARD = 1000  # the sim prior has ~5k frames: several shards, some straddling episodes


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    # test jobs travel by value: a worker cannot import the tests tree (only hsr_curate)
    ray.cloudpickle.register_pickle_by_value(sys.modules[FlakyJob.__module__])
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def encoder(sim_prior):
    from hsr_curate.latent.behavior import VAEParams
    from hsr_curate.retrieve.behavior import get_encoder

    return get_encoder(open_dataset(sim_prior), VAEParams(epochs=2, hidden=32))


def _latents(store: Path, results: list[dict]) -> list[tuple[np.ndarray, ...]]:
    return [read_latents(ShardStore(store).read(r["key"])) for r in results]


def test_shard_plan_covers_every_row_once(sim_prior):
    src = open_dataset(sim_prior)
    shards = plan_shards(source_urls(src), SHARD)
    assert sum(s.rows for s in shards) == src.num_frames and len(shards) > 2
    idx = np.concatenate([read_shard(s, ["index"]).column("index").to_numpy() for s in shards])
    assert np.array_equal(np.sort(idx), np.arange(src.num_frames))
    # a file:// URL reads the same rows as the path (how workers read object-store URLs)
    url = plan_shards([f"file://{source_urls(src)[0]}"], SHARD)[1]
    assert read_shard(url, ["index"]).equals(read_shard(shards[1], ["index"]))
    assert url.fingerprint == shards[1].fingerprint  # content, not location
    remote = plan_shards(source_urls(src, remote_base=f"file://{sim_prior}"), SHARD)
    assert [s.url.startswith("file://") for s in remote] == [True] * len(shards)
    assert [s.key("j") for s in remote] == [s.key("j") for s in shards]  # same content keys


def test_stable_top_merge_equals_global_top_k():
    rng = np.random.default_rng(0)
    score = rng.integers(0, 20, 5000).astype(np.float64)  # many ties
    index = rng.permutation(5000)
    want = stable_top(score, index, 700)
    parts = []
    for a in range(0, 5000, 900):
        s, i = score[a : a + 900], index[a : a + 900]
        t = stable_top(s, i, 700)
        e = np.zeros(len(t), np.int64)
        parts.append({"index": i[t], "episode_index": e, "frame_index": e, "score": s[t], "scored": len(s)})
    got = merge_top_k(parts, 700)
    assert np.array_equal(got["index"], index[want]) and got["scored"] == 5000


def test_ray_encode_equals_local_and_resumes(sim_prior, encoder, tmp_path, ray_cluster):
    src = open_dataset(sim_prior)
    loc = PriorShards.build(src, encoder, LocalEngine(), tmp_path / "local", SHARD)
    rem = PriorShards.build(src, encoder, RayEngine(workers=2), tmp_path / "ray", SHARD)
    r_loc, r_ray = loc.encode(), rem.encode()
    assert [r["key"] for r in r_loc] == [r["key"] for r in r_ray]
    assert all(r["computed"] for r in r_ray)
    for a, b in zip(_latents(tmp_path / "local", r_loc), _latents(tmp_path / "ray", r_ray), strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    # resume: nothing is recomputed; a lost shard is the only one recomputed
    again = rem.encode()
    assert not any(r["computed"] for r in again)
    ShardStore(tmp_path / "ray").path(r_ray[1]["key"]).unlink()
    again = rem.encode()
    assert [r["computed"] for r in again] == [i == 1 for i in range(len(again))]
    # distributed top-k over D_lang-like episodes is exactly the local one
    zt = _latents(tmp_path / "local", r_loc)[0][3][:200]
    eps = list(range(0, src.num_episodes, 3))
    a, b = loc.top_k(zt, 600, eps), rem.top_k(zt, 600, eps)
    assert all(np.array_equal(a[c], b[c]) for c in ("index", "episode_index", "frame_index", "score"))
    assert set(a["episode_index"].tolist()) <= set(eps)


def _plan(sim_prior, sim_targets, tmp_path, engine: str) -> Path:
    from hsr_curate.skills.skillset import SkillSet
    from hsr_curate.skills.stage import run_cluster

    skills = tmp_path / f"skills-{engine}"
    # a private embedding cache per engine, so the ray run computes instead of reading local's chunks
    emb = EmbedderConfig(cache_dir=tmp_path / f"emb-{engine}")
    run_cluster(sim_prior, skills, ClusterConfig(embedder=emb, engine=EngineConfig(name=engine, workers=2)))
    ss = SkillSet.load(skills)
    spec = json.loads((sim_targets / "meta" / "hsr_sim.json").read_text())["tasks"][0]
    texts = [s["instruction"] for s in spec["subtasks"]]
    idx, _ = ss.assign(texts)
    plan = {
        "instruction": spec["instruction"],
        "skills_dir": str(skills),
        "chosen": {
            "subtasks": [{"instruction": t, "skill_index": int(i)} for t, i in zip(texts, idx, strict=True)]
        },
    }
    p = tmp_path / f"PLAN-{engine}.json"
    p.write_text(json.dumps(plan))
    return p


def test_cluster_and_retrieve_on_ray_equal_local(sim_prior, sim_targets, tmp_path, ray_cluster):
    from hsr_curate.retrieve.pipeline import retrieve

    plans = {e: _plan(sim_prior, sim_targets, tmp_path, e) for e in ("local", "ray")}
    sk = {e: tmp_path / f"skills-{e}" for e in plans}
    assert (
        json.loads((sk["local"] / "skills.json").read_text())["skills"]
        == json.loads((sk["ray"] / "skills.json").read_text())["skills"]
    )
    pd.testing.assert_frame_equal(
        pd.read_parquet(sk["local"] / "episode_skills.parquet"),
        pd.read_parquet(sk["ray"] / "episode_skills.parquet"),
    )
    task = json.loads(plans["local"].read_text())["instruction"]
    for method in ("hsr", "br"):
        man = {}
        for e in ("local", "ray"):
            cfg = RetrieveConfig(
                method=method,
                vae_epochs=2,
                vae_hidden=32,
                no_copy=True,
                embedder=EmbedderConfig(cache_dir=tmp_path / f"emb-r-{method}-{e}"),
                engine=EngineConfig(
                    name=e, workers=2, shard_frames=SHARD, features=tmp_path / f"feat-{method}-{e}"
                ),
            )
            out = tmp_path / f"{method}-{e}"
            retrieve(sim_prior, sim_targets, out, cfg=cfg, plan=plans[e], target_task=task)
            man[e] = pd.read_parquet(out / "manifest.parquet")
        assert len(man["local"]) > 0
        pd.testing.assert_frame_equal(man["local"], man["ray"], check_exact=True)


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_failed_shard_is_retried(engine, tmp_path, request):
    if engine == "ray":
        request.getfixturevalue("ray_cluster")
    eng = get_engine(engine, workers=2)
    assert eng.map(FlakyJob(tmp_path), [1, 2, 3]) == [10, 20, 30]


def test_bad_input_is_not_retried_and_unknown_engine_is_refused(tmp_path):
    calls = []

    def job(item):
        calls.append(item)
        raise DataError(f"{item}: bad field")

    with pytest.raises(DataError):
        LocalEngine(max_retries=3).map(job, ["x.parquet"])
    assert calls == ["x.parquet"]
    with pytest.raises(HsrError, match="--engine"):
        get_engine("spark")


def test_sharded_embedder_equals_across_engines_and_caches(tmp_path, ray_cluster):
    texts = ["open the drawer", "close the drawer", "turn on the stove", "open the drawer"] + [
        f"put the block {i} in the basket" for i in range(20)
    ]
    a = ShardedEmbedder(engine=LocalEngine(), cache_dir=tmp_path / "a", chunk_size=8)
    b = ShardedEmbedder(engine=RayEngine(workers=2), cache_dir=tmp_path / "b", chunk_size=8)
    va, vb = a.embed(texts), b.embed(texts)
    assert np.array_equal(va, vb) and va.shape == (len(texts), 384)
    assert np.array_equal(va[0], va[3]) and a.last_computed == 23
    assert np.array_equal(a.embed(texts[::-1]), va[::-1]) and a.last_computed == 0  # cached, order-free


def test_encode_cli_writes_features_and_resumes(sim_prior, sim_targets, tmp_path):
    from _helpers import invoke

    feats = tmp_path / "feats"
    args = ("encode", str(sim_prior), "--epochs", "2", "--features", str(feats), "--shard-frames", "1500")
    r = invoke(*args, "--json")
    assert r.exit_code == 0, r.stderr
    f = json.loads(r.stdout)["features"]
    src = open_dataset(sim_prior)
    assert f["frames"] == src.num_frames and f["computed"] == f["shards"] > 1 and f["reused"] == 0
    man = json.loads((feats / "manifest.json").read_text())
    assert sum(s["rows"] for s in man["shards"]) == src.num_frames
    f2 = json.loads(invoke(*args, "--json").stdout)["features"]
    assert f2["computed"] == 0 and f2["reused"] == f["shards"]
    # retrieve with the same store reuses every latent: BR scores the whole prior, writes no shard
    before = sorted(p.name for p in feats.glob("shard-*.parquet"))
    (tmp_path / "run.yaml").write_text("retrieve:\n  vae_epochs: 2\n")
    task = json.loads((sim_targets / "meta" / "hsr_sim.json").read_text())["tasks"][0]["instruction"]
    r = invoke(
        "retrieve", "--prior", str(sim_prior), "--target", str(sim_targets), "--target-task", task,
        "--method", "br", "--no-copy", "--features", str(feats), "--shard-frames", "1500",
        "--config", str(tmp_path / "run.yaml"), "--out", str(tmp_path / "br"), "--json",
    )  # fmt: skip
    assert r.exit_code == 0, r.stderr
    assert sorted(p.name for p in feats.glob("shard-*.parquet")) == before
    assert json.loads(r.stdout)["tasks"][0]["stages"]["br"]["frames"] > 0
    shutil.rmtree(feats)
    bad = invoke("encode", str(sim_prior), "--features", str(feats), "--engine", "spark")
    assert bad.exit_code == 2 and "engine" in bad.stderr and not feats.exists()


def test_hub_prior_without_local_data_reads_from_hf_urls(sim_prior, tmp_path):
    """A Hub prior whose data/ is not downloaded: workers get hf://datasets/<repo>@<rev>/... URLs."""
    meta_only = tmp_path / "hub_copy"
    shutil.copytree(sim_prior / "meta", meta_only / "meta")
    src = open_dataset(meta_only, repo_id="org/prior")
    src.revision = "v1.0"
    urls = source_urls(src)
    assert urls and all(u.startswith("hf://datasets/org/prior@v1.0/data/") for u in urls)
    assert [u.split("@v1.0/")[1] for u in urls] == [
        str(p.relative_to(sim_prior)) for p in sorted((sim_prior / "data").rglob("*.parquet"))
    ]
    local_only = open_dataset(meta_only)  # a local root with no data files and no remote base
    with pytest.raises(DataError, match="remote-base"):
        source_urls(local_only)


def test_shards_align_to_row_groups_and_split_only_oversized_ones():
    from hsr_curate.scale.shards import _ranges

    assert _ranges([34, 45, 47, 42, 44], 100) == [(0, 79), (79, 168), (168, 212)]
    assert _ranges([250, 10, 300], 100) == [(0, 100), (100, 200), (200, 250), (250, 260), (260, 360),
                                            (360, 460), (460, 560)]  # fmt: skip
    for groups in ([1], [5] * 40, [7, 300, 2, 2, 99, 100, 101]):
        r = _ranges(groups, 100)
        assert r[0][0] == 0 and r[-1][1] == sum(groups)
        assert all(a < b <= a + 100 for a, b in r) and all(r[i][1] == r[i + 1][0] for i in range(len(r) - 1))


def test_flow_latents_and_threshold_on_ray_equal_local(sim_prior, tmp_path, ray_cluster):
    """Frame latents (optical flow of the agent view, look-ahead across shard ends) and BR's
    two-pass threshold selection give the same arrays on both engines."""
    from hsr_curate.latent.vision import FrameFeatures, ImageEncoder, ImageVAEParams
    from hsr_curate.scale.cameras import camera_spec
    from hsr_curate.scale.image_jobs import FrameFeatureJob, FrameLatentJob

    src = open_dataset(sim_prior)
    camera = camera_spec(src)
    feats = FrameFeatures.from_config("flow", RetrieveConfig().vision, src.fps)
    plan = PriorShards.over(src, FrameLatentJob(b"", camera, feats), LocalEngine(), SHARD).shards
    x = FrameFeatureJob(camera, feats, keep=0.3)(plan[0])[3]
    enc = ImageEncoder(ImageVAEParams(epochs=1, grid=feats.grid)).fit(x)
    runs = {}
    for name, engine in (("local", LocalEngine()), ("ray", RayEngine(workers=2))):
        job = FrameLatentJob(enc.to_bytes(), camera, feats, str(tmp_path / name))
        shards = PriorShards.over(src, job, engine, SHARD)
        runs[name] = (shards.latents(), shards.above(shards.latents().z[:50], 0.75))
    (la, (ta, ca)), (lb, (tb, cb)) = runs["local"], runs["ray"]
    assert len(la) == src.num_frames and np.array_equal(la.z, lb.z) and ca == cb
    assert all(np.array_equal(ta[c], tb[c]) for c in ("index", "episode_index", "frame_index", "score"))
