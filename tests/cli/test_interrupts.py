"""Ctrl-C is a failure: exit 130, one line, nothing half-written (issue #14, items 1 and 2).

The subprocess tests send a real SIGINT to the console script (to its process group, as a
terminal's Ctrl-C does); the in-process ones interrupt each verb's stage mid-write, so every verb
is covered without paying a subprocess start (10+ s of imports) per verb.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _helpers import invoke

from hsr_curate.fsutil import atomic_dir

CLI = str(Path(sys.executable).with_name("hsr-curate"))


def _env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "HF_HUB_OFFLINE": "1", **extra}
    env.pop("HSR_CURATE_DEBUG", None)
    return env


def _terminal_sigint() -> None:
    """In the child: SIGINT as a terminal's foreground job has it. A test run started in the
    background (``nohup make test &``) inherits SIGINT ignored, and an ignored SIGINT is left
    ignored by Python and by the CLI, as a background job's should be."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _popen(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, env=_env(),
        preexec_fn=_terminal_sigint,
    )  # fmt: skip


def _wait_for(cond, timeout: float, proc: subprocess.Popen) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"exited early ({proc.returncode}): {proc.communicate()[1][-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("the run never reached the point to interrupt")
        time.sleep(0.2)


def _ctrl_c(proc: subprocess.Popen, limit: float) -> tuple[int, str, float]:
    """SIGINT to the process group; (exit code, stderr, seconds until it exited)."""
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError(f"still running {limit:.0f} s after SIGINT (hang)") from None
    return proc.returncode, err, time.monotonic() - t0


def _leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


@pytest.fixture(scope="module")
def tiny_target(tmp_path_factory) -> Path:
    from hsr_curate.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("t") / "target", n_episodes=2, length=12)


def test_sigint_during_train_exits_130_and_writes_nothing(tiny_target, tmp_path):
    out = tmp_path / "run"
    cmd = [CLI, "train", "--target", str(tiny_target), "--mode", "bc", "--out", str(out)]
    cmd += ["--pretrain-steps", "0", "--finetune-steps", "1000000", "--batch-size", "8"]
    cmd += ["--save-every", "1000000"]  # no checkpoint yet: nothing to keep
    p = _popen(cmd)
    _wait_for(lambda: (tmp_path / "run.partial").is_dir(), 240, p)
    time.sleep(3)  # inside the training loop
    rc, err, secs = _ctrl_c(p, 30)
    assert rc == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "interrupted; nothing written"
    assert not out.exists() and _leftovers(tmp_path, "run") == []
    assert not (tmp_path / "run.partial").exists()  # used to stay, refusing a rerun with other flags


def test_sigint_during_sim_generate_stops_fast_and_leaves_no_temp_dir(tmp_path):
    """lerobot's writer cleanup used to wait forever on image-writer threads that were gone."""
    out = tmp_path / "prior"
    cmd = [CLI, "sim", "generate", "--suite", "prior", "--episodes-per-task", "3", "--image-size", "16"]
    cmd += ["--workers", "2", "--out", str(out)]
    p = _popen(cmd)

    def writing() -> bool:
        tmps = [q for q in tmp_path.glob(".prior.tmp-*") if (q / "meta").is_dir()]
        return bool(tmps) and any(tmps[0].rglob("*.png"))

    _wait_for(writing, 240, p)
    rc, err, secs = _ctrl_c(p, 30)
    assert rc == 130, err[-2000:]
    assert secs < 15, f"took {secs:.1f} s to stop"
    assert err.strip().splitlines()[-1] == "interrupted; nothing written"
    assert not out.exists() and _leftovers(tmp_path, "prior") == []


def _interrupting(out_arg: int):
    """A stage stand-in that dies of Ctrl-C halfway through writing its output (arg ``out_arg``)."""

    def stage(*args, **kwargs):
        out = kwargs.get("out") or kwargs.get("out_dir") or args[out_arg]
        with atomic_dir(out, overwrite=bool(kwargs.get("overwrite"))) as tmp:
            (tmp / "half.txt").write_text("half")
            raise KeyboardInterrupt

    return stage


VERBS = {
    "cluster": ("hsr_curate.skills.stage.run_cluster", 1, ["cluster", "PRIOR", "--out", "OUT"]),
    "retrieve": (
        "hsr_curate.retrieve.pipeline.retrieve",
        2,
        ["retrieve", "--prior", "PRIOR", "--target", "PRIOR", "--out", "OUT", "--method", "all"],
    ),
    "train": (
        "hsr_curate.train.two_stage.train",
        3,
        ["train", "--target", "PRIOR", "--mode", "bc", "--out", "OUT"],
    ),
}


@pytest.mark.parametrize("verb", sorted(VERBS))
@pytest.mark.parametrize("existing", [False, True], ids=["new", "overwrite"])
def test_every_verb_exits_130_on_interrupt(monkeypatch, tmp_path, verb, existing):
    import importlib

    target, out_pos, argv = VERBS[verb]
    mod, name = target.rsplit(".", 1)
    monkeypatch.setattr(importlib.import_module(mod), name, _interrupting(out_pos))
    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "old.txt").write_text("old")
    args = [str(tmp_path) if a == "PRIOR" else str(out) if a == "OUT" else a for a in argv]
    res = invoke(*args, *(["--overwrite"] if existing else []))
    assert res.exit_code == 130
    line = res.stderr.strip().splitlines()[-1]
    if existing:
        assert line == f"interrupted; kept the old output ({out})"
        assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    else:
        assert line == "interrupted; nothing written" and not out.exists()
    assert _leftovers(tmp_path, "out") == []


def test_score_interrupted_keeps_skills_json(monkeypatch, tmp_path):
    """score writes a new skills dir (atomically): an interrupt leaves the input and an old output."""
    import hsr_curate.skills.confidence as conf
    from hsr_curate.fsutil import atomic_dir

    skills, scored = tmp_path / "skills", tmp_path / "scored"
    for d in (skills, scored):
        d.mkdir()
        (d / "skills.json").write_text("{}")

    def stage(prior, skills_dir, cfg, out=None, overwrite=False, **kw):
        with atomic_dir(out, overwrite=overwrite) as tmp:
            (tmp / "skills.json").write_text('{"half": true}')
            raise KeyboardInterrupt

    monkeypatch.setattr(conf, "run_score", stage)
    res = invoke("score", str(tmp_path), "--skills", str(skills), "--out", str(scored), "--overwrite")
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == f"interrupted; kept the old output ({scored})"
    for d in (skills, scored):
        assert (d / "skills.json").read_text() == "{}" and sorted(p.name for p in d.iterdir()) == [
            "skills.json"
        ]
