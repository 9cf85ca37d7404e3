"""Training modes, determinism, resume, refusal to overwrite, and the ``train`` verb."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hsr_curate.errors import HsrError
from hsr_curate.train.two_stage import plan_phases, train, work_dir_for


def _weights(run):
    from safetensors.numpy import load_file

    return load_file(str(run / "model.safetensors"))


@pytest.mark.parametrize(
    ("mode", "available", "expect"),
    [
        ("bc", {"target"}, [("bc", 8, [("target", 1.0)])]),
        ("cotrain", {"target", "d_lang", "d_rerank"}, [("cotrain", 8, [("target", 0.5), ("d_rerank", 0.5)])]),
        ("cotrain", {"target", "d_lang"}, [("cotrain", 8, [("target", 0.5), ("d_lang", 0.5)])]),
        (
            "two-stage",
            {"target", "d_lang", "d_rerank"},
            [("pretrain", 4, [("d_lang", 1.0)]), ("finetune", 4, [("target", 0.5), ("d_rerank", 0.5)])],
        ),
        (
            "two-stage",
            {"target", "d_lang"},
            [("pretrain", 4, [("d_lang", 1.0)]), ("finetune", 4, [("target", 1.0)])],
        ),
    ],
)
def test_plan_stages(tiny_config, mode, available, expect):
    plans = plan_phases(tiny_config(mode=mode), available)
    assert [(p.name, p.steps, p.parts) for p in plans] == expect
    assert sum(p.steps for p in plans) == 8  # same total in every mode


def test_plan_stages_errors_and_target_only(tiny_config):
    with pytest.raises(HsrError, match="d_lang"):
        plan_phases(tiny_config(mode="two-stage"), {"target"})
    with pytest.raises(HsrError, match="cotrain"):
        plan_phases(tiny_config(mode="cotrain"), {"target"})
    plans = plan_phases(tiny_config(finetune_on="target"), {"target", "d_lang", "d_rerank"})
    assert plans[1].parts == [("target", 1.0)]


def test_two_stage_is_deterministic_and_resumable(tiny_config, target_root, retrieved_dir, tmp_path):
    from hsr_curate.train.policy import load_checkpoint

    cfg = tiny_config()
    a = train(target_root, retrieved_dir, cfg, tmp_path / "a", show_progress=False)
    assert a.total_steps == 8 and [s["name"] for s in a.stages] == ["pretrain", "finetune"]
    assert a.stages[1]["datasets"]["d_rerank"]["frames"] == 16
    assert a.stages[1]["datasets"]["d_rerank"]["root"] == str(retrieved_dir / "d_rerank")  # what it read
    assert json.loads((tmp_path / "a" / "run.json").read_text())["mode"] == "two-stage"
    assert not work_dir_for(tmp_path / "a").exists()
    train(target_root, retrieved_dir, cfg, tmp_path / "b", show_progress=False)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)
    # interrupted after 5 steps (inside the finetune stage), then resumed: same weights as uninterrupted
    part = train(target_root, retrieved_dir, cfg, tmp_path / "c", show_progress=False, stop_after=5)
    assert part.total_steps == 5 and not (tmp_path / "c").exists()
    assert (work_dir_for(tmp_path / "c") / "checkpoints" / "last" / "trainer.pt").is_file()
    c = train(target_root, retrieved_dir, cfg, tmp_path / "c", show_progress=False)
    assert c.resumed_from == 5 and c.total_steps == 8
    wc = _weights(tmp_path / "c")
    assert all(np.array_equal(wa[k], wc[k]) for k in wa)
    other = train(target_root, retrieved_dir, tiny_config(seed=1), tmp_path / "d", show_progress=False)
    assert other.total_steps == 8 and not all(np.array_equal(wa[k], _weights(tmp_path / "d")[k]) for k in wa)
    pol = load_checkpoint(tmp_path / "a")
    obs = {"observation.state": np.zeros(8, np.float32)}
    obs |= {f"observation.images.{c}": np.zeros((16, 16, 3), np.uint8) for c in ("image", "wrist_image")}
    assert pol.act(obs, "pick up the red block").shape == (7,)
    with pytest.raises(HsrError, match="exists"):
        train(target_root, retrieved_dir, cfg, tmp_path / "a", show_progress=False)


def test_bc_needs_no_retrieval_but_cotrain_does(tiny_config, target_root, tmp_path):
    r = train(
        target_root, None, tiny_config(mode="bc", use_images=False), tmp_path / "bc", show_progress=False
    )
    assert r.stages == [
        {
            "name": "bc",
            "steps": 8,
            "datasets": {
                "target": {
                    "root": str(target_root),
                    "weight": 1.0,
                    "frames": 36,
                    "episodes": 3,
                    "frame_weights": False,
                }
            },
        }  # fmt: skip
    ]
    with pytest.raises(HsrError, match="--retrieved"):
        train(target_root, None, tiny_config(mode="cotrain"), tmp_path / "co", show_progress=False)


def test_changed_config_does_not_resume_silently(tiny_config, target_root, retrieved_dir, tmp_path):
    cfg = tiny_config(mode="cotrain", use_images=False)
    train(target_root, retrieved_dir, cfg, tmp_path / "r", show_progress=False, stop_after=2)
    with pytest.raises(HsrError, match="holds a checkpoint at step 2 of a run with other config/data") as e:
        train(
            target_root, retrieved_dir, tiny_config(mode="cotrain", use_images=False, seed=3), tmp_path / "r"
        )
    assert "--overwrite to discard it" in str(e.value)
    r = train(target_root, retrieved_dir, cfg.model_copy(update={"seed": 3}), tmp_path / "r", overwrite=True)
    assert r.resumed_from is None and r.total_steps == 8


def test_failed_run_leaves_no_partial_to_block_the_corrected_rerun(tiny_config, target_root, tmp_path):
    """A run that fails on its data (here: cameras the retrieved set lacks) before any checkpoint
    used to leave ``run.partial/run_key.json``, and the corrected rerun was refused for it."""
    from hsr_curate.data import make_synthetic_dataset

    make_synthetic_dataset(tmp_path / "ret" / "d_lang", n_episodes=2, length=10, cameras=(), seed=2)
    out = tmp_path / "run"
    with pytest.raises(HsrError, match="not in dataset"):
        train(target_root, tmp_path / "ret", tiny_config(mode="cotrain"), out, show_progress=False)
    assert not work_dir_for(out).exists() and not out.exists()
    r = train(
        target_root, tmp_path / "ret", tiny_config(mode="cotrain", use_images=False), out, show_progress=False
    )
    assert r.total_steps == 8 and (out / "run.json").is_file()


def test_partial_without_checkpoint_is_replaced_by_another_run(tiny_config, target_root, tmp_path):
    """A ``.partial`` with no checkpoint (a run killed before its first save) holds no progress:
    a run with another key replaces it without --overwrite."""
    out = tmp_path / "run"
    work = work_dir_for(out)
    work.mkdir()
    (work / "run_key.json").write_text(json.dumps({"key": "another run"}))
    r = train(target_root, None, tiny_config(mode="bc", use_images=False), out, show_progress=False)
    assert r.total_steps == 8 and r.resumed_from is None and not work.exists()


def _interrupt_at(monkeypatch, at_step: int) -> None:
    """Ctrl-C inside the bundled training loop when it reaches ``at_step``."""
    import hsr_curate.train.trainer as trainer

    real_fit = trainer.fit

    def fit(*args, **kw):
        def on_step(step, total, loss):
            if step == at_step:
                raise KeyboardInterrupt

        return real_fit(*args[:7], on_step, *args[8:], **kw)  # two_stage passes them positionally

    monkeypatch.setattr(trainer, "fit", fit)


def _bc_args(target_root, out) -> list[str]:
    return ["train", "--target", str(target_root), "--mode", "bc", "--no-use-images", "--out", str(out),
            "--pretrain-steps", "4", "--finetune-steps", "4", "--batch-size", "8", "--chunk", "4",
            "--save-every", "3"]  # fmt: skip


def test_interrupt_before_a_checkpoint_leaves_nothing(monkeypatch, target_root, tmp_path):
    from _helpers import invoke

    _interrupt_at(monkeypatch, 2)
    out = tmp_path / "run"
    res = invoke(*_bc_args(target_root, out))
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == "interrupted; nothing written"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_interrupt_after_a_checkpoint_says_the_run_is_kept_and_resumes(monkeypatch, target_root, tmp_path):
    """The interrupt line used to say "nothing written" while ``run.partial`` kept a checkpoint."""
    from _helpers import invoke

    _interrupt_at(monkeypatch, 5)  # the checkpoint of step 3 is on disk
    out = tmp_path / "run"
    res = invoke(*_bc_args(target_root, out))
    assert res.exit_code == 130
    work = work_dir_for(out)
    assert res.stderr.strip().splitlines()[-1] == (
        f"interrupted; kept the resumable dir {work} (its finished steps: rerun the same command to resume)"
    )
    assert (work / "checkpoints" / "last" / "trainer.pt").is_file() and not out.exists()
    monkeypatch.undo()
    res = invoke(*_bc_args(target_root, out), "--json")
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["resumed_from"] == 3 and doc["total_steps"] == 8 and not work.exists()


def test_train_verb_json(tiny_config, target_root, retrieved_dir, tmp_path):
    from typer.testing import CliRunner

    from hsr_curate.cli import app

    yaml_cfg = tmp_path / "run.yaml"
    yaml_cfg.write_text("train:\n  batch_size: 8\n  chunk: 4\n  image_size: 16\n  use_images: false\n")
    args = ["train", "--target", str(target_root), "--retrieved", str(retrieved_dir), "--mode", "cotrain"]
    args += [
        "--pretrain-steps",
        "2",
        "--finetune-steps",
        "2",
        "--target-ratio",
        "0.75",
        "--config",
        str(yaml_cfg),
    ]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["mode"] == "cotrain" and doc["total_steps"] == 4 and doc["config"]["target_ratio"] == 0.75
    assert doc["stages"][0]["datasets"]["d_rerank"]["weight"] == 0.25
    assert (tmp_path / "run" / "policy.json").is_file()


def test_spatial_softmax_run_is_deterministic_and_finetunes_with_its_encoder(
    tiny_config, target_root, retrieved_dir, tmp_path
):
    """``encoder`` reaches the checkpoint; a run is bit-identical per seed; ``--pretrained`` keeps it."""
    cfg = tiny_config(mode="bc", encoder="spatial_softmax", coord_conv=True)
    train(target_root, None, cfg, tmp_path / "a", show_progress=False)
    train(target_root, None, cfg, tmp_path / "b", show_progress=False)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert any(k.endswith("log_temp") for k in wa) and all(np.array_equal(wa[k], wb[k]) for k in wa)
    saved = json.loads((tmp_path / "a" / "policy.json").read_text())["config"]
    assert saved["encoder"] == "spatial_softmax" and saved["coord_conv"] is True
    # finetuning from it (the encoder flag of the new config is ignored: the checkpoint decides)
    fine = tiny_config(mode="bc", pretrained=str(tmp_path / "a"), pretrain_steps=0, finetune_steps=2)
    train(target_root, None, fine, tmp_path / "c", show_progress=False)
    assert json.loads((tmp_path / "c" / "policy.json").read_text())["config"]["encoder"] == "spatial_softmax"


def test_retrieved_frames_beside_the_target_are_trained_as_the_target_task(tiny_config):
    """retrieved_task=target relabels retrieved data only in stages that mix it with the target;
    two-stage pretraining on d_lang alone keeps the prior's own instructions."""
    from hsr_curate.train.two_stage import _View, pool_views

    plans = plan_phases(tiny_config(mode="two-stage"), {"target", "d_lang", "d_rerank"})
    lang, target = _View("d_lang", False), _View("target", False)
    assert pool_views(plans, relabel=True) == [lang, target, _View("d_rerank", True)]
    assert pool_views(plans, relabel=False) == [lang, target, _View("d_rerank", False)]
    co = plan_phases(tiny_config(mode="cotrain"), {"target", "d_lang"})
    assert _View("d_lang", True) in pool_views(co, relabel=True)


def test_retrieved_task_changes_what_is_learned(tiny_config, target_root, retrieved_dir, tmp_path):
    from hsr_curate.data import make_synthetic_dataset, open_dataset
    from hsr_curate.train.two_stage import target_instruction

    single = make_synthetic_dataset(
        tmp_path / "single", n_episodes=2, length=10, cameras=("image", "wrist_image"),
        tasks=("put the bowl on the plate",), seed=1,
    )  # fmt: skip
    assert target_instruction(open_dataset(single)) == "put the bowl on the plate"

    own = train(single, retrieved_dir, tiny_config(mode="cotrain", retrieved_task="own"), tmp_path / "o",
                show_progress=False)  # fmt: skip
    tgt = train(single, retrieved_dir, tiny_config(mode="cotrain", retrieved_task="target"), tmp_path / "t",
                show_progress=False)  # fmt: skip
    train(single, retrieved_dir, tiny_config(mode="cotrain"), tmp_path / "a", show_progress=False)
    wo, wt, wa = _weights(tmp_path / "o"), _weights(tmp_path / "t"), _weights(tmp_path / "a")
    assert any(not np.array_equal(wo[k], wt[k]) for k in wo)
    assert all(np.array_equal(wt[k], wa[k]) for k in wt)  # single-task target: auto = target
    assert own.total_steps == tgt.total_steps
    with pytest.raises(HsrError, match="--retrieved-task own"):  # the fixture target has two tasks
        target_instruction(open_dataset(target_root))


def test_iwr_frame_weights_change_what_the_trainer_samples(retrieved_dir, tmp_path):
    """sample_weights.parquet (IWR) reaches the bundled trainer: frames are drawn by weight."""
    import shutil

    import pandas as pd
    import torch

    from hsr_curate.data import open_dataset
    from hsr_curate.export.weights import WEIGHTS_FILE
    from hsr_curate.train.trainer import _sample
    from hsr_curate.train.two_stage import TrainSet

    sub = tmp_path / "d_rerank"
    shutil.copytree(retrieved_dir / "d_rerank", sub)
    assert TrainSet(open_dataset(sub)).frame_weights() is None  # no file: uniform
    eps = open_dataset(sub).episodes.sort_values("from_index")
    first = np.arange(int(eps["from_index"].iloc[0]), int(eps["from_index"].iloc[0] + eps["length"].iloc[0]))
    pd.DataFrame({"index": first, "weight": 9.0}).to_parquet(sub / WEIGHTS_FILE)  # others fall back to 1
    w = TrainSet(open_dataset(sub)).frame_weights()
    assert w is not None and len(w) == int(eps["length"].sum()) and (w[: len(first)] == 9).all()
    assert (w[len(first) :] == 1).all()

    idx = torch.arange(len(w))
    gen = torch.Generator().manual_seed(0)
    uniform = _sample([(idx, 1.0, None)], 20000, gen)
    weighted = _sample([(idx, 1.0, torch.from_numpy(w / w.sum()))], 20000, gen)
    share = len(first) / len(w)
    assert abs(float((uniform < len(first)).float().mean()) - share) < 0.02
    assert abs(float((weighted < len(first)).float().mean()) - 9 * share / (9 * share + 1 - share)) < 0.02
    # a mixture keeps each part's share and weights frames only within their part
    mixed = _sample([(idx, 0.5, torch.from_numpy(w / w.sum())), (idx + 1000, 0.5, None)], 20000, gen)
    assert abs(float((mixed >= 1000).float().mean()) - 0.5) < 0.02


def test_a_retrieved_set_of_segments_shorter_than_the_chunk_is_warned_about(
    tiny_config, target_root, retrieved_dir, tmp_path, capsys
):
    """d_rerank's segments (8 frames) are shorter than a 10-action chunk: most of its chunks are
    masked past the segment's end, and the run says so (stderr, run.json ``notes``); d_lang's 10-frame
    episodes and the target are not flagged, and a 4-action chunk flags nothing."""
    from hsr_curate.train.run_result import short_segment_notes

    res = train(target_root, retrieved_dir, tiny_config(chunk=10), tmp_path / "a", show_progress=False)
    assert len(res.notes) == 1 and res.notes[0].startswith("train: d_rerank: median segment 8 frames")
    assert "100% of its 2 segments" in res.notes[0]
    assert "d_rerank: median segment 8 frames" in capsys.readouterr().err
    assert json.loads((tmp_path / "a" / "run.json").read_text())["notes"] == res.notes
    assert train(target_root, retrieved_dir, tiny_config(), tmp_path / "b", show_progress=False).notes == []
    assert short_segment_notes({"d_rerank": np.array([2, 3, 40])}, 8)[0].startswith(
        "train: d_rerank: median segment 3 frames, shorter than the action chunk (8); 67% of its 3"
    )
    assert short_segment_notes({"target": np.array([2]), "d_lang": np.array([])}, 8) == []


def _no_copy_retrieval(tmp_path, prior):
    """A hand-made ``retrieve --no-copy`` output over ``prior``: d_lang = episodes 0-1 whole,
    d_rerank = three short segments, one of them at its episode's end."""
    import pandas as pd

    out = tmp_path / "ret"
    out.mkdir()
    rows = pd.DataFrame(
        {
            "episode_index": [0, 1, 2, 2, 3],
            "from_frame": [0, 0, 2, 6, 9],
            "to_frame": [12, 12, 4, 7, 12],
            "stage": ["lang", "lang", "rerank", "rerank", "rerank"],
        }
    )
    rows.to_parquet(out / "manifest.parquet", index=False)
    (out / "retrieval.json").write_text(json.dumps({"prior": {"root": str(prior)}}))
    return out


def test_source_actions_read_each_segment_chunk_from_its_prior_episode(tiny_config, target_root, tmp_path):
    """``retrieved_actions: source``: the frames past a segment's end (up to chunk - 1, within the
    episode) are read for its last frames' action labels and weigh 0, so they are never sampled;
    ``segment`` (the default) reads the segment alone, as its written subset holds it."""
    from hsr_curate.data import make_synthetic_dataset, open_dataset
    from hsr_curate.train.two_stage import open_inputs

    prior = make_synthetic_dataset(tmp_path / "prior", n_episodes=4, length=12, image_shape=None, seed=5)
    ret = _no_copy_retrieval(tmp_path, prior)
    sets = open_inputs(target_root, ret, "two-stage", context=3)
    rr = sets["d_rerank"]
    frames = rr.load(use_images=False)
    # segments [2,4) -> read [2,7); [6,7) -> [6,10); [9,12) -> [9,12): the episode ends there
    assert len(frames) == 5 + 4 + 3 and rr.sampled_frames == 2 + 1 + 3
    assert rr.frame_weights().tolist() == [1, 1, 0, 0, 0] + [1, 0, 0, 0] + [1, 1, 1]
    src = open_dataset(prior)
    ep2 = src.episodes.set_index("episode_index").loc[2, "from_index"]
    from hsr_curate.train.data import load_frames

    whole = load_frames(src, episodes=[2], use_images=False)
    np.testing.assert_array_equal(frames.action[:5], whole.action[2:7])  # the source's later actions
    assert int(frames.ep_end[0]) == 5 and ep2 >= 0  # a chunk from the segment's frames runs to frame 7
    assert sets["d_lang"].frame_weights() is None  # whole episodes: nothing past their end to read
    assert open_inputs(target_root, ret, "two-stage")["d_rerank"].frame_weights() is None  # segment


def test_train_with_source_actions_trains_on_the_segments_frames_and_warns_of_nothing(
    tiny_config, target_root, retrieved_dir, tmp_path
):
    from hsr_curate.data import make_synthetic_dataset
    from hsr_curate.errors import ConfigError, DataError

    prior = make_synthetic_dataset(
        tmp_path / "prior", n_episodes=4, length=12, seed=5, cameras=("image", "wrist_image")
    )
    ret = _no_copy_retrieval(tmp_path, prior)
    seg = train(target_root, ret, tiny_config(), tmp_path / "seg", show_progress=False)
    assert seg.notes and "d_rerank" in seg.notes[0]  # 1-3 frame segments against a 4-action chunk
    src = train(
        target_root, ret, tiny_config(retrieved_actions="source"), tmp_path / "src", show_progress=False
    )
    assert src.notes == [] and src.stages[1]["datasets"]["d_rerank"]["frames"] == 6  # sampled frames
    assert _weights(tmp_path / "src").keys() == _weights(tmp_path / "seg").keys()
    assert any(
        not np.array_equal(a, _weights(tmp_path / "seg")[k]) for k, a in _weights(tmp_path / "src").items()
    )  # other labels, another policy
    with pytest.raises(DataError, match="no manifest.parquet"):  # copied subsets only: no prior to read
        train(target_root, retrieved_dir, tiny_config(retrieved_actions="source"), tmp_path / "x")
    with pytest.raises(ConfigError, match="bundled policy only"):
        train(target_root, ret, tiny_config(retrieved_actions="source", policy="lerobot:act"), tmp_path / "y")


def test_a_non_finite_loss_stops_the_run_before_any_checkpoint(
    tiny_config, target_root, tmp_path, monkeypatch
):
    """A NaN loss (non-finite data that got past the readers, or a learning rate that diverges) is an
    error naming the step; before, training went on, printed ``loss nan`` and wrote a NaN policy."""
    import torch

    import hsr_curate.train.trainer as trainer

    real = trainer.chunk_loss

    def nan_at_step_2(pred, target, valid, loss):
        calls["n"] += 1
        out = real(pred, target, valid, loss)
        return out * torch.nan if calls["n"] == 2 else out

    calls = {"n": 0}
    monkeypatch.setattr(trainer, "chunk_loss", nan_at_step_2)
    with pytest.raises(HsrError, match=r"train: the loss is nan at step 2 \(phase 'bc'\)"):
        train(target_root, None, tiny_config(mode="bc", save_every=1), tmp_path / "run", show_progress=False)
    assert not (tmp_path / "run").exists()
    last = work_dir_for(tmp_path / "run") / "checkpoints" / "last"
    assert not last.exists() or json.loads((last / "policy.json").read_text())["step"] == 1  # not step 2
