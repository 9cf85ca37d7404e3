"""The bench's cached steps: a re-run runs none, a change reruns exactly what is downstream of it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd

TASK = "white_mug_in_microwave_and_close"
EVERY_STEP = {"generate", "cluster+score", "plan", "retrieve", "train", "eval", "report"}


def _ran(bench) -> list[tuple[str, str]]:
    return [(s.kind, s.output) for s in bench.ran]


def test_steps_rerun_only_downstream_of_a_change(sim_prior: Path, tmp_path: Path, monkeypatch) -> None:
    from hsr_curate.bench import runner
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc", "random"]})
    first = runner.run_steps(cfg, tmp_path)
    assert {k for k, _ in _ran(first)} == EVERY_STEP  # the prior is given: only the target is generated
    assert list(first.results.columns) == list(pd.read_csv(tmp_path / "results.csv").columns)

    again = runner.run_steps(cfg, tmp_path)
    assert _ran(again) == []
    pd.testing.assert_frame_equal(again.results, first.results)

    # a cached step missing a file later steps read (deleted by hand) runs again, as the dry run
    # says, instead of failing the run with a FileNotFoundError; what it reads did not change
    (tmp_path / "retrieved" / "random" / TASK / "manifest.parquet").unlink()
    assert runner.preview_steps(cfg, tmp_path)["steps"]["to_run"] == {"retrieve": 1}
    mended = runner.run_steps(cfg, tmp_path)
    assert _ran(mended) == [("retrieve", f"retrieved/random/{TASK}")]
    pd.testing.assert_frame_equal(mended.results, first.results)

    # the evaluation's rollouts: every evaluation reruns (and the table), no checkpoint is retrained
    fewer = cfg.model_copy(update={"episodes": 2})
    ev = runner.run_steps(fewer, tmp_path)
    assert _ran(ev) == [
        ("eval", f"runs/bc/{TASK}/seed0"),
        ("eval", f"runs/random/{TASK}/seed0"),
        ("report", "results.csv"),
    ]
    assert ev.results["episodes"].tolist() == [2, 2]

    # a retrieval parameter of one method: its retrieval and its cell; not generate/cluster/plan,
    # nor the cell that reads no retrieval
    variants = runner.variants

    def more_random(methods, ablations=False):
        return [
            dataclasses.replace(v, retrieve={"random_fraction": 0.5}) if v.name == "random" else v
            for v in variants(methods, ablations)
        ]

    monkeypatch.setattr(runner, "variants", more_random)
    rv = runner.run_steps(fewer, tmp_path)
    assert _ran(rv) == [
        ("retrieve", f"retrieved/random/{TASK}"),
        ("train", f"runs/random/{TASK}/seed0"),
        ("eval", f"runs/random/{TASK}/seed0"),
        ("report", "results.csv"),
    ]
    bc = rv.results[rv.results["method"] == "bc"].reset_index(drop=True)
    pd.testing.assert_frame_equal(bc, ev.results[ev.results["method"] == "bc"].reset_index(drop=True))
    rand = rv.results.set_index("method").loc["random"]
    assert rand["retrieved_frames"] > ev.results.set_index("method").loc["random", "retrieved_frames"]


def test_cells_with_the_same_inputs_train_once(sim_prior: Path, tmp_path: Path, monkeypatch) -> None:
    """Two names for one retrieval (as the rules planner's plans give HSR and its plan ablations):
    the second cell is a copy of the first, and equals what training it alone gives."""
    from hsr_curate.bench import runner
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    variants = runner.variants

    def with_twin(methods, ablations=False):
        vs = variants(methods, ablations)
        return [*vs, dataclasses.replace(next(v for v in vs if v.name == "random"), name="random-twin")]

    monkeypatch.setattr(runner, "variants", with_twin)
    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc", "random"]})
    twin_dir = tmp_path / "both" / "runs" / "random-twin" / TASK / "seed0"
    stale = twin_dir.with_name("seed0.partial")  # left by a run killed before the twin existed
    stale.mkdir(parents=True)
    (stale / "run_key.json").write_text('{"key": "old"}')
    first = runner.run_steps(cfg, tmp_path / "both")
    ran = _ran(first)
    assert ("train", f"runs/random/{TASK}/seed0") in ran and ("train", f"runs/bc/{TASK}/seed0") in ran
    assert ("copy", f"runs/random-twin/{TASK}/seed0") in ran
    assert not any(o == f"runs/random-twin/{TASK}/seed0" for k, o in ran if k in ("train", "eval"))
    twin_eval = json.loads(
        (tmp_path / "both" / "runs" / "random-twin" / TASK / "seed0" / "eval.json").read_text()
    )
    assert twin_eval["same_as"] == f"runs/random/{TASK}/seed0"
    twin_run = json.loads((twin_dir / "run.json").read_text())
    assert Path(twin_run["out"]) == twin_dir and twin_run["same_as"] == twin_eval["same_as"]
    assert not stale.exists()
    rows = first.results.set_index("method")
    assert rows.loc["random-twin", "success_rate"] == rows.loc["random", "success_rate"]
    assert _ran(runner.run_steps(cfg, tmp_path / "both")) == []  # the copy is cached like a cell

    # the cell that reads no retrieval (bc) has other inputs: trained, not copied
    assert ("copy", f"runs/bc/{TASK}/seed0") not in ran
    # the copy is exactly what training the twin on its own gives (a fresh bench dir, one method)
    monkeypatch.setattr(
        runner, "variants", lambda m, a=False: [v for v in with_twin(m, a) if v.name == "random-twin"]
    )
    alone = runner.run_steps(cfg, tmp_path / "alone")
    assert ("train", f"runs/random-twin/{TASK}/seed0") in _ran(alone)
    solo = json.loads(
        (tmp_path / "alone" / "runs" / "random-twin" / TASK / "seed0" / "eval.json").read_text()
    )
    assert solo["outcomes"] == twin_eval["outcomes"] and solo["progress"] == twin_eval["progress"]


def test_the_language_rule_keys_only_language_ranked_retrievals(monkeypatch):
    """A change to which episodes the language stage keeps (its ``RULES``) re-retrieves hsr and
    language in existing bench dirs, and leaves the other methods' cached retrievals alone."""
    from hsr_curate.bench.keys import retrieve_key
    from hsr_curate.config import RetrieveConfig
    from hsr_curate.retrieve import language
    from hsr_curate.sim.tasks import get_suite

    spec = get_suite("targets")[0]

    def keys() -> dict[str, str]:
        return {
            m: retrieve_key("p", "s", RetrieveConfig(method=m), "{}", spec, 5)
            for m in ("hsr", "language", "br")
        }

    before = keys()
    monkeypatch.setattr(language, "RULES", language.RULES + 1)
    after = keys()
    assert before["hsr"] != after["hsr"] and before["language"] != after["language"]
    assert before["br"] == after["br"]


def test_base_policy_is_trained_once_and_every_cell_starts_from_it(sim_prior: Path, tmp_path: Path) -> None:
    """``--base-policy prior``: one policy trained on the whole prior, which each cell finetunes
    (its normalisation is the base's, fit on the prior, not the target's); a change to the base
    retrains it and every cell, and ``none`` keeps the from-scratch cells' keys."""
    from hsr_curate.bench import runner
    from hsr_curate.bench.keys import train_key
    from hsr_curate.cache import stable_hash
    from hsr_curate.config import BENCH_PRESETS, BenchConfig, TrainConfig
    from hsr_curate.sim.tasks import get_suite

    tiny = {**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc"]}
    cfg = BenchConfig(**tiny, base_policy="prior", base_steps=30)
    first = runner.run_steps(cfg, tmp_path)
    cell = tmp_path / "runs" / "bc" / TASK / "seed0"
    assert _ran(first)[:2] == [("generate", f"data/targets/{TASK}-5"), ("base", "base")]
    base_run = json.loads((tmp_path / "base" / "run.json").read_text())
    assert base_run["total_steps"] == 30 and base_run["stages"][0]["datasets"]["target"]["episodes"] > 5
    assert base_run["stages"][0]["datasets"]["target"]["root"] == str(sim_prior)  # the prior, by its path
    assert json.loads((cell / "run.json").read_text())["config"]["pretrained"] == str(
        (tmp_path / "base").resolve()
    )
    norm = json.loads((cell / "normalization.json").read_text())
    assert norm == json.loads((tmp_path / "base" / "normalization.json").read_text())
    assert first.results["base_policy"].tolist() == ["prior"]
    assert "base policy" in (tmp_path / "results.md").read_text()

    assert _ran(runner.run_steps(cfg, tmp_path)) == []
    longer = runner.run_steps(cfg.model_copy(update={"base_steps": 40}), tmp_path)
    assert [k for k, _ in _ran(longer)] == ["base", "train", "eval", "report"]

    scratch = runner.run_steps(BenchConfig(**tiny), tmp_path / "scratch")
    assert "base" not in {k for k, _ in _ran(scratch)} and not (tmp_path / "scratch" / "base").exists()
    own = tmp_path / "scratch" / "runs" / "bc" / TASK / "seed0"
    assert json.loads((own / "normalization.json").read_text()) != norm
    assert scratch.results["base_policy"].tolist() == ["none"]
    assert "base policy" not in (tmp_path / "scratch" / "results.md").read_text()
    # from scratch, a cell's key is the one bench dirs made before the option hold
    spec = next(s for s in get_suite("targets") if s.name == TASK)
    tcfg = TrainConfig(mode="bc", obs="lowdim")
    # (TrainConfig's fields then: retrieved_actions came later, and at its default is not hashed)
    before = {k: v for k, v in tcfg.model_dump(mode="json").items() if k != "retrieved_actions"}
    assert train_key("r", tcfg, spec, 5) == stable_hash("r", before, TASK, 5)
    source = TrainConfig(mode="bc", obs="lowdim", retrieved_actions="source")
    assert train_key("r", source, spec, 5) == stable_hash("r", source.model_dump(mode="json"), TASK, 5)
    assert train_key("r", tcfg, spec, 5) != train_key("r", tcfg, spec, 5, "b")


def test_a_checkpoint_dir_as_base_policy(sim_prior: Path, tmp_path: Path) -> None:
    """``--base-policy DIR``: every cell starts from that checkpoint, keyed by its bytes (a copy
    elsewhere is the same base, a changed one retrains), and a dir that is not a checkpoint for the
    bench's observations stops the bench with one line naming the file and field."""
    import hashlib
    import shutil

    import pytest

    from hsr_curate.bench import runner
    from hsr_curate.config import BENCH_PRESETS, BenchConfig
    from hsr_curate.errors import HsrError

    tiny = {**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc"]}
    trained = runner.run_steps(BenchConfig(**tiny, base_policy="prior", base_steps=30), tmp_path / "a")
    assert ("base", "base") in _ran(trained)
    given = tmp_path / "elsewhere" / "my-base"
    shutil.copytree(tmp_path / "a" / "base", given)
    cfg = BenchConfig(**tiny, base_policy=str(given))
    assert cfg.base_policy == given and BenchConfig(base_policy="prior").base_policy == "prior"
    b = runner.run_steps(cfg, tmp_path / "b")
    assert "base" not in {k for k, _ in _ran(b)} and not (tmp_path / "b" / "base").exists()
    cell = Path("runs") / "bc" / TASK / "seed0"
    assert json.loads((tmp_path / "b" / cell / "run.json").read_text())["config"]["pretrained"] == str(
        given.resolve()
    )

    def weights(d: Path) -> str:
        return hashlib.sha256((d / cell / "model.safetensors").read_bytes()).hexdigest()

    assert weights(tmp_path / "b") == weights(tmp_path / "a")  # the same base, the same cell
    assert b.results["base_policy"].tolist() == [str(given)]
    assert f"base policy `{given}`" in (tmp_path / "b" / "results.md").read_text()

    moved = shutil.move(given, tmp_path / "moved")
    again = runner.run_steps(cfg.model_copy(update={"base_policy": Path(moved)}), tmp_path / "b")
    assert _ran(again) == [("report", "results.csv")]  # nothing retrained; the table names the new path
    shutil.copy(tmp_path / "b" / cell / "model.safetensors", Path(moved) / "model.safetensors")  # new weights
    changed = runner.run_steps(cfg.model_copy(update={"base_policy": Path(moved)}), tmp_path / "b")
    assert [k for k, _ in _ran(changed)] == ["train", "eval", "report"]

    with pytest.raises(HsrError, match=r"nope/policy.json: checkpoint has no policy.json"):
        runner.run_steps(cfg.model_copy(update={"base_policy": tmp_path / "nope"}), tmp_path / "c")
    meta = json.loads((Path(moved) / "policy.json").read_text())
    meta["config"]["obs"] = "image"
    (Path(moved) / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(HsrError, match=r"policy.json: field 'config.obs' is 'image', the bench's obs is"):
        runner.run_steps(cfg.model_copy(update={"base_policy": Path(moved)}), tmp_path / "c")
    (Path(moved) / "policy.json").write_text("{not json")
    with pytest.raises(HsrError, match=r"policy.json: not valid JSON"):
        runner.run_steps(cfg.model_copy(update={"base_policy": Path(moved)}), tmp_path / "c")
    assert not (tmp_path / "c").exists()  # checked before any step wrote


def test_dry_run_says_what_would_run_and_writes_nothing(sim_prior: Path, tmp_path: Path) -> None:
    """``bench --dry-run``: the cached steps, the steps and cells a run would compute, and a time
    estimate from the BENCH_DIR's earlier runs; it computes and writes nothing."""
    from typer.testing import CliRunner

    from hsr_curate.bench import runner
    from hsr_curate.cli import app
    from hsr_curate.config import BENCH_PRESETS, BenchConfig
    from hsr_curate.errors import DataError

    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": sim_prior, "methods": ["bc", "random"]})
    out = tmp_path / "b"
    fresh = runner.preview_steps(cfg, out)
    assert not out.exists()
    to_run = {"generate": 1, "cluster+score": 1, "plan": 1, "retrieve": 1}  # the prior is given
    assert fresh["steps"] == {"to_run": to_run, "cached": {}}
    # bc's cell reads no retrieval: it is known to train; random's waits for its retrieval's key
    assert fresh["cells"] == {
        "total": 2, "cached": 0, "train": 1, "evaluate": 0, "copy": 0, "unknown": 1, "to_run": 2
    }  # fmt: skip
    assert fresh["estimate"] is None

    runner.run_steps(cfg, out)
    files = sorted(p.relative_to(out) for p in out.rglob("*"))
    again = runner.preview_steps(cfg, out)
    assert again["steps"]["to_run"] == {} and again["pending"] == [] and again["estimate"] is None
    assert again["cells"]["cached"] == 2 and again["cells"]["to_run"] == 0
    # a plan file left by other settings is not the plan: its retrieval and cell wait for the new one
    plan = next((out / "plans").rglob("*.json"))
    key_file = plan.with_name(f".{plan.name}.key")
    key = key_file.read_text()
    key_file.write_text("other settings")
    stale = runner.preview_steps(cfg, out)
    assert stale["steps"]["to_run"] == {"plan": 1, "retrieve": 1} and stale["cells"]["unknown"] == 1
    key_file.write_text(key)

    # a second seed: two cells to train, at the first run's pace per cell
    two = cfg.model_copy(update={"seeds": [0, 1]})
    more = runner.preview_steps(two, out)
    assert more["cells"] == {
        "total": 4, "cached": 2, "train": 2, "evaluate": 0, "copy": 0, "unknown": 0, "to_run": 2
    }  # fmt: skip
    history = json.loads((out / runner.HISTORY).read_text())
    # the prior was given: the one generate step is a target's, timed as that part
    assert history["parts"].keys() == {"generate:targets"}
    assert history["parts"]["generate:targets"]["ran"] == 1
    per_cell = history["seconds"]["cells (wall)"] / history["ran"]["eval"]
    assert more["estimate"] == {"seconds": {"cells": round(2 * per_cell, 1)}, "total": round(2 * per_cell, 1)}

    args = ["bench", "--preset", "tiny", "--prior", str(sim_prior), "--methods", "bc,random"]
    args += ["--seeds", "0,1", "--out", str(out)]
    res = CliRunner().invoke(app, [*args, "--dry-run", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["cells"] == more["cells"]
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == files  # nothing written
    (out / runner.HISTORY).write_text(json.dumps(history) + "\n{not json\n")
    bad = CliRunner().invoke(app, [*args, "--dry-run"])  # the CLI's entry point prints it as one line
    assert isinstance(bad.exception, DataError)
    assert str(bad.exception).startswith(f"{out / runner.HISTORY}: line 2: not a bench run's record")
    (out / runner.HISTORY).write_text(json.dumps(history) + "\n")
    ran = runner.run_steps(two, out)  # and the run does what the preview said
    assert [k for k, _ in _ran(ran) if k in ("train", "copy")] == ["train", "train"]
    # a cell trained but not evaluated (its eval.json deleted) is one to evaluate, not to train
    (out / "runs" / "bc" / TASK / "seed1" / "eval.json").unlink()
    left = runner.preview_steps(two, out)["cells"]
    assert (left["train"], left["evaluate"], left["to_run"]) == (0, 1, 1)
    assert [k for k, _ in _ran(runner.run_steps(two, out)) if k != "report"] == ["eval"]


def test_estimate_paces_the_prior_and_the_targets_each_by_their_own_steps(tmp_path: Path) -> None:
    """Generating the prior takes minutes, a target's demos seconds: a run that only has targets to
    generate is estimated at the targets' pace, not at the average generate step's. A history from
    before parts were recorded falls back to that average."""
    from hsr_curate.bench.runner import estimate

    old = {"seconds": {"generate": 310.0}, "ran": {"generate": 3}}  # a line from before parts
    new = {
        "seconds": {"generate": 310.0, "cells (wall)": 40.0},
        "ran": {"generate": 3, "eval": 4},
        "parts": {
            "generate:prior": {"seconds": 300.0, "ran": 1},
            "generate:targets": {"seconds": 10.0, "ran": 2},
        },
    }
    history = tmp_path / "timings-history.jsonl"
    history.write_text(json.dumps(old) + "\n")
    eight = {"generate:targets": 8}
    assert estimate(history, {"generate": 8}, 0, eight) == {"seconds": {"generate": 826.7}, "total": 826.7}
    history.write_text(json.dumps(old) + "\n" + json.dumps(new) + "\n")
    assert estimate(history, {"generate": 8}, 2, eight) == {
        "seconds": {"generate": 40.0, "cells": 20.0},
        "total": 60.0,
    }
    both = estimate(history, {"generate": 2}, 0, {"generate:prior": 1, "generate:targets": 1})
    assert both == {"seconds": {"generate": 305.0}, "total": 305.0}
    # a part no run recorded is paced as its kind: the newest run's average generate step
    other = estimate(history, {"generate": 1}, 0, {"generate:other": 1})
    assert other == {"seconds": {"generate": 103.3}, "total": 103.3}


def test_a_given_prior_is_keyed_by_its_files_not_only_its_path(sim_prior: Path, tmp_path: Path) -> None:
    """``bench --prior DIR`` regenerated or edited in place must not serve steps computed from the
    old prior: its key follows the files (path, size, mtime), and a dry run then re-runs cluster."""
    import os
    import shutil

    from hsr_curate.bench import runner
    from hsr_curate.bench.keys import given_prior_key
    from hsr_curate.config import BENCH_PRESETS, BenchConfig

    prior = tmp_path / "prior"
    shutil.copytree(sim_prior, prior)
    key = given_prior_key(prior)
    assert given_prior_key(prior) == key  # reading it changes nothing
    data = sorted((prior / "data").rglob("*.parquet"))[0]
    st = data.stat()
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # rewritten in place
    assert given_prior_key(prior) != key
    cfg = BenchConfig(**{**BENCH_PRESETS["tiny"], "prior": prior, "methods": ["hsr"]})
    b = runner.Bench(cfg, tmp_path / "b", dry_run=True)
    b.preview()
    assert b.prior_key == given_prior_key(prior)
