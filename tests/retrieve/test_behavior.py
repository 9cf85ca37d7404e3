import numpy as np

from hsr_curate.data import open_dataset
from hsr_curate.latent.behavior import BehaviorEncoder, VAEParams, nearest_target_score
from hsr_curate.retrieve.behavior import encode_source, encoder_dir, get_encoder

P = VAEParams(latent=4, epochs=3, hidden=32, batch_size=64)


def test_fit_transform_deterministic_and_roundtrip(tmp_path):
    x = np.random.default_rng(0).normal(size=(300, 6)).astype(np.float32)
    a = BehaviorEncoder(P).fit(x)
    b = BehaviorEncoder(P).fit(x)
    za = a.transform(x)
    assert za.shape == (300, 4) and za.dtype == np.float32
    np.testing.assert_allclose(za, b.transform(x), atol=1e-6)
    a.save(tmp_path)
    np.testing.assert_allclose(BehaviorEncoder.load(tmp_path).transform(x), za, atol=1e-6)
    assert a.history_[-1] < a.history_[0]


def test_constant_dims_stay_finite():
    x = np.zeros((100, 3), np.float32)
    x[:, 0] = np.arange(100)
    z = BehaviorEncoder(P).fit(x).transform(x)
    assert np.isfinite(z).all()


def test_encoder_cached_by_fingerprint_and_config(synth):
    src = open_dataset(synth["prior"])
    enc = get_encoder(src, P)
    d = encoder_dir(src, P)
    assert (d / "model.safetensors").is_file()
    again = get_encoder(src, P)
    assert again.history_ == enc.history_  # loaded, not retrained
    assert encoder_dir(src, VAEParams(latent=5, epochs=3, hidden=32)) != d
    lat = encode_source(src, enc)
    assert len(lat) == src.num_frames and lat.z.shape[1] == 4
    sub = encode_source(src, enc, episodes=[2, 3])
    assert set(sub.episode_index.tolist()) == {2, 3}


def test_encoder_cache_is_written_while_another_process_writes_it(synth, tmp_path, monkeypatch):
    """Two retrievals on one prior (two terminals, Ray workers) may finish the same encoder at once:
    a cache entry is last-writer-wins, never an output another run's lock refuses."""
    import subprocess
    import sys

    from hsr_curate.fsutil import lock_path

    monkeypatch.setenv("HSR_CURATE_CACHE", str(tmp_path / "cache"))
    src = open_dataset(synth["prior"])
    lock = lock_path(encoder_dir(src, P))
    lock.parent.mkdir(parents=True)
    hold = (
        "import fcntl, sys, time; f = open(sys.argv[1], 'w'); fcntl.flock(f, fcntl.LOCK_EX); "
        "print(1, flush=True); time.sleep(120)"
    )
    holder = subprocess.Popen([sys.executable, "-c", hold, str(lock)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "1"  # another process is writing the entry
        get_encoder(src, P)
    finally:
        holder.kill()
        holder.wait()
    assert (encoder_dir(src, P) / "model.safetensors").is_file()


def test_nearest_target_score_matches_brute_force():
    rng = np.random.default_rng(1)
    z, zt = rng.normal(size=(500, 8)).astype(np.float32), rng.normal(size=(40, 8)).astype(np.float32)
    brute = -np.sqrt(((z[:, None, :] - zt[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(nearest_target_score(z, zt), brute, rtol=1e-4, atol=1e-4)


def test_refit_forgets_the_first_fit():
    rng = np.random.default_rng(2)
    x1 = rng.normal(size=(200, 6)).astype(np.float32)
    x2 = (5 + 3 * rng.normal(size=(150, 6))).astype(np.float32)
    enc = BehaviorEncoder(P).fit(x1).fit(x2)
    fresh = BehaviorEncoder(P).fit(x2)
    np.testing.assert_array_equal(enc.mean_, fresh.mean_)
    np.testing.assert_array_equal(enc.std_, fresh.std_)
    assert enc.history_ == fresh.history_ and len(enc.history_) == P.epochs
    np.testing.assert_array_equal(enc.transform(x2), fresh.transform(x2))


def test_fit_leaves_torch_global_rng_alone_and_reports_epochs():
    import torch

    x = np.random.default_rng(3).normal(size=(200, 6)).astype(np.float32)
    torch.manual_seed(1234)
    state = torch.get_rng_state().clone()
    seen: list[tuple[int, float]] = []
    enc = BehaviorEncoder(P).fit(x, on_epoch=lambda epoch, loss: seen.append((epoch, loss)))
    assert torch.equal(torch.get_rng_state(), state)
    assert seen == list(enumerate(enc.history_)) and len(seen) == P.epochs
    torch.manual_seed(99)  # another global seed: the fit is the same (it never reads the global RNG)
    np.testing.assert_array_equal(BehaviorEncoder(P).fit(x).transform(x), enc.transform(x))
