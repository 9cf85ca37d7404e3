"""The README's "one stage at a time" block works as typed, command by command (issue #14).

The commands are parsed from README.md itself, so the test breaks when the README drifts. Each
one runs as its own ``hsr-curate`` subprocess in a fresh working directory, with ``MUJOCO_GL``,
``PYOPENGL_PLATFORM`` and ``DISPLAY`` removed from the environment (a new user's headless shell).

Sizes are the one thing changed, by a small documented table (:data:`SMALL`: a value the README
gives is replaced; :data:`BUDGET`: a flag is set, replacing the README's value if it has one),
so the default run takes a couple of minutes; every other flag stays as typed, including flags
the README may add later. ``test_readme_block_at_readme_sizes`` (``slow``) keeps the README's
dataset and evaluation sizes and shrinks only the training budgets.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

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


def _run_block(tmp: Path, small: dict[str, str], budget: dict) -> list[str]:
    env, outs = _env(tmp), []
    for args in readme_commands():
        cmd = sized(args, tmp, small, budget)
        r = subprocess.run([CLI, *cmd], cwd=tmp, env=env, capture_output=True, text=True, timeout=1800)
        assert r.returncode == 0, f"hsr-curate {shlex.join(cmd)} -> {r.returncode}\n{r.stderr[-4000:]}"
        outs.append(r.stdout)
    return outs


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
    _check_outputs(tmp_path, _run_block(tmp_path, SMALL, BUDGET))


@pytest.mark.slow
def test_readme_block_at_readme_sizes(tmp_path):
    """The README's own dataset and evaluation sizes; only the training budgets are shrunk."""
    budget = {k: v for k, v in BUDGET.items() if k != ("sim", "generate")}
    _check_outputs(tmp_path, _run_block(tmp_path, {}, budget))
