"""The README's "one stage at a time" block works as typed, command by command (issue #14).

The commands are parsed from README.md itself, so the test breaks when the README drifts. Each
one runs as its own ``hsr-curate`` subprocess in a fresh working directory, with ``MUJOCO_GL``,
``PYOPENGL_PLATFORM`` and ``DISPLAY`` removed from the environment (a new user's headless shell).

Sizes are the one thing changed, by a small documented table (:data:`SMALL`: a value the README
gives is replaced; :data:`BUDGET`: a flag is set, replacing the README's value if it has one),
so the default run takes a couple of minutes; every other flag stays as typed, including flags
the README may add later. ``test_readme_block_at_readme_sizes`` (``slow``) keeps the README's
dataset and evaluation sizes and shrinks only the training budgets.

The suite runs in one process on two cores, and this block is two to three minutes of
subprocesses, most of it importing torch and lerobot. So in a one-process run the block starts
in a thread when the session does (``tests/conftest.py``, :class:`BlockRun`), runs beside the
other tests on the core they leave idle, and ``test_readme_block_runs_as_typed``, collected last,
checks what it did. Under pytest-xdist, or run alone, the test runs the block itself.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import threading
from pathlib import Path
from subprocess import PIPE

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
BLOCK = "one stage at a time"
CLI = str(Path(sys.executable).with_name("hsr-curate"))

#: flag -> value used instead of the README's (only where the README gives the flag)
SMALL = {"--episodes-per-task": "1", "--episodes": "1", "--seeds": "0"}
#: (verb...) -> flags set on that command: budgets the README leaves at their defaults
BUDGET = {
    ("sim", "generate"): {"--image-size": "32", "--workers": "2"},
    ("score",): {"--steps": "20"},
    ("retrieve",): {"--vae-epochs": "2"},
    ("train",): {"--pretrain-steps": "10", "--finetune-steps": "10", "--batch-size": "16"},
}


def readme_commands() -> list[list[str]]:
    """The ``hsr-curate ...`` lines of the README's "one stage at a time" code block (args only)."""
    text = README.read_text()
    at = text.index(BLOCK)
    start = text.index("```bash", at) + len("```bash")
    block = text[start : text.index("```", start)]
    cmds = [shlex.split(line, comments=True) for line in block.splitlines()]
    return [c[1:] for c in cmds if c and c[0] == "hsr-curate"]


def set_flag(args: list[str], flag: str, value: str, only_if_present: bool = False) -> list[str]:
    """``args`` with ``flag value`` (replacing a value the command already has)."""
    args = list(args)
    if flag in args:
        args[args.index(flag) + 1] = value
    elif not only_if_present:
        args += [flag, value]
    return args


def sized(args: list[str], tmp: Path, small: dict[str, str], budget: dict) -> list[str]:
    for flag, value in small.items():
        args = set_flag(args, flag, value, only_if_present=True)
    for verb, flags in budget.items():
        if tuple(args[: len(verb)]) == verb:
            for flag, value in flags.items():
                args = set_flag(args, flag, value.format(tmp=tmp))
    return args


def _env(tmp: Path) -> dict[str, str]:
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "HF_HUB_OFFLINE": "1"}
    env["HSR_CURATE_CACHE"] = str(tmp / "cache")
    for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "HSR_CURATE_DEBUG"):
        env.pop(k, None)
    return env


def _run_block(tmp: Path, small: dict[str, str], budget: dict, run: BlockRun | None = None) -> list[str]:
    """Each command in order in ``tmp``; their stdout. ``run``: the thread's record, to stop it."""
    env, outs = _env(tmp), []
    for args in readme_commands():
        cmd = sized(args, tmp, small, budget)
        with subprocess.Popen([CLI, *cmd], cwd=tmp, env=env, stdout=PIPE, stderr=PIPE, text=True) as p:
            if run is not None:
                run.procs.append(p)
                if run.stopped:  # stop() came while this command was starting
                    p.kill()
            try:
                out, err = p.communicate(timeout=1800)
            except BaseException:
                p.kill()
                raise
        assert p.returncode == 0, f"hsr-curate {shlex.join(cmd)} -> {p.returncode}\n{err[-4000:]}"
        outs.append(out)
    return outs


class BlockRun:
    """The block run in a thread in ``tmp`` (started by ``tests/conftest.py`` with the session);
    :meth:`result` waits for it and re-raises its failure, :meth:`stop` ends it early."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.procs = tmp, []
        self.outs: list[str] | None = None
        self.error: BaseException | None = None
        self.stopped = False
        self.thread = threading.Thread(target=self._run, name="readme-block", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.outs = _run_block(self.tmp, SMALL, BUDGET, self)
        except BaseException as e:  # noqa: BLE001 - handed to the test that checks the run
            self.error = e

    def result(self) -> list[str]:
        while self.thread.is_alive():
            self.thread.join(1.0)  # timed, so that pytest-timeout's SIGALRM can end the wait
        if self.error is not None:
            raise self.error
        assert self.outs is not None
        return self.outs

    def stop(self) -> None:
        """Kill the running command: the session ended before the test collected the result."""
        self.stopped = True
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        self.thread.join(30)


#: the session's BlockRun, when tests/conftest.py started one
BACKGROUND: dict[str, BlockRun] = {}


def test_readme_block_is_parsed():
    cmds = readme_commands()
    verbs = [c[0] if c[0] != "sim" else f"sim {c[1]}" for c in cmds]
    for v in ("sim generate", "info", "cluster", "score", "plan", "retrieve", "train", "sim eval"):
        assert v in verbs, f"README's '{BLOCK}' block lost `hsr-curate {v}`"
    assert all(k in " ".join(sum(cmds, [])) for k in SMALL), "a size flag SMALL shrinks is gone"


def _check_outputs(tmp: Path, outs: list[str]) -> None:
    made = ("data/prior/meta/info.json", "data/target/meta/hsr_sim.json", "skills/skills.json", "PLAN.json")
    made += ("skills-scored/skills.json", "skills-scored/score.json")  # score's own output dir
    for p in made:
        assert (tmp / p).is_file(), p
    assert (tmp / "retrieved" / "retrieval.json").is_file()
    assert (tmp / "run" / "policy.json").is_file()
    assert any("average" in o for o in outs)  # sim eval's table


def test_readme_block_runs_as_typed(tmp_path):
    run = BACKGROUND.pop("block", None)
    if run is None:
        _check_outputs(tmp_path, _run_block(tmp_path, SMALL, BUDGET))
    else:
        _check_outputs(run.tmp, run.result())


@pytest.mark.slow
def test_readme_block_at_readme_sizes(tmp_path):
    """The README's own dataset and evaluation sizes; only the training budgets are shrunk."""
    budget = {k: v for k, v in BUDGET.items() if k != ("sim", "generate")}
    _check_outputs(tmp_path, _run_block(tmp_path, {}, budget))
