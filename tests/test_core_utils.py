"""Shared building blocks: atomic outputs, content hashes, the cached text embedder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hsr_curate.cache import stable_hash
from hsr_curate.errors import HsrError
from hsr_curate.fsutil import atomic_dir, atomic_file


def test_atomic_dir_success_and_failure(tmp_path: Path):
    out = tmp_path / "artifact"
    with atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("1")
        assert not out.exists()
    assert (out / "a.txt").read_text() == "1"
    with pytest.raises(HsrError, match="--overwrite"), atomic_dir(out):
        pass
    with pytest.raises(RuntimeError), atomic_dir(out, overwrite=True) as tmp:
        (tmp / "b.txt").write_text("2")
        raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["artifact"]  # no temp dir left behind
    assert (out / "a.txt").exists() and not (out / "b.txt").exists()
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "c.txt").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == ["c.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["artifact"]


def test_atomic_file(tmp_path: Path):
    f = tmp_path / "x.json"
    with pytest.raises(ValueError), atomic_file(f) as tmp:
        tmp.write_text("half")
        raise ValueError
    assert list(tmp_path.iterdir()) == []


def test_stable_hash_is_order_insensitive_for_dicts():
    assert stable_hash({"a": 1, "b": 2}) == stable_hash({"b": 2, "a": 1})
    assert stable_hash({"a": 1}) != stable_hash({"a": 2})


def test_text_embedder_caches_on_disk(tmp_path: Path):
    from hsr_curate.text import TextEmbedder

    e = TextEmbedder(cache_dir=tmp_path / "emb")
    v = e.embed(["open the drawer", "close the drawer", "open the drawer"])
    assert v.shape == (3, 384) and v.dtype == np.float32
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-4)
    assert np.allclose(v[0], v[2]) and e.last_computed == 2
    e2 = TextEmbedder(cache_dir=tmp_path / "emb")  # a new process would see the same files
    v2 = e2.embed(["close the drawer", "open the drawer"])
    assert e2.last_computed == 0 and np.allclose(v2[1], v[0], atol=1e-6)


def test_text_embedders_sharing_a_cache_keep_each_others_strings(tmp_path: Path):
    """Two processes embedding different strings into one cache: both strings stay, each with its
    own vector (the old two-file cache kept only the last writer's, or paired one's texts with the
    other's vectors)."""
    from hsr_curate.text import TextEmbedder

    a, b = TextEmbedder(cache_dir=tmp_path / "emb"), TextEmbedder(cache_dir=tmp_path / "emb")
    assert a._load_cache() == {} and b._load_cache() == {}  # both read the cache before either saved
    va, vb = a.embed(["open the drawer"]), b.embed(["turn on the stove"])
    vu = b.embed(["mets la crème brûlée au four"])  # not ASCII: the texts are stored as UTF-8
    assert sorted(p.name for p in (tmp_path / "emb").iterdir()) == ["embeddings.npz"]
    c = TextEmbedder(cache_dir=tmp_path / "emb")
    vc = c.embed(["turn on the stove", "open the drawer", "mets la crème brûlée au four"])
    assert c.last_computed == 0
    assert np.array_equal(vc[0], vb[0]) and np.array_equal(vc[1], va[0]) and np.array_equal(vc[2], vu[0])
    (tmp_path / "emb" / "embeddings.npz").write_bytes(b"not a zip")  # corrupt: rebuilt, not trusted
    d = TextEmbedder(cache_dir=tmp_path / "emb")
    assert np.allclose(d.embed(["open the drawer"]), va, atol=1e-6) and d.last_computed == 1


def test_unknown_model_path_is_clear(tmp_path: Path):
    from hsr_curate.text import TextEmbedder

    with pytest.raises(HsrError, match="does not exist"):
        TextEmbedder(str(tmp_path / "no-such-model")).embed(["x"])
