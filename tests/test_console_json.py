"""``--json`` prints a stage's typed result with one serialiser (hsr_curate.console.print_json)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hsr_curate.console import dumps, print_json
from hsr_curate.train.two_stage import RunResult


@dataclass
class _Inner:
    where: Path
    n: np.int64


@dataclass
class _Result:
    out: Path
    parts: list[_Inner] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def test_a_result_prints_field_by_field_with_paths_as_str(capsys):
    r = _Result(Path("a/b"), [_Inner(Path("c"), np.int64(3))], {"p": Path("d")})
    print_json(r)
    assert json.loads(capsys.readouterr().out) == {
        "out": "a/b",
        "parts": [{"where": "c", "n": 3}],
        "extra": {"p": "d"},
    }


def test_train_json_is_its_run_result():
    r = RunResult(
        Path("run"), "bc", "bundled", 4, [{"name": "bc", "steps": 4}], 0.5, 1.0, 2.0, None, {"lr": 1}
    )
    assert json.loads(dumps(r)) == r.to_json()  # the same document train --json printed before
