"""``retrieval.json`` as the report reads it: a bad field is one line naming the file and field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _helpers import invoke

from hsr_curate.errors import DataError
from hsr_curate.report.artifacts import find_runs

SUMMARY = {
    "schema_version": 1,
    "method": "hsr",
    "prior": {"root": "data/prior", "frames": 5074},
    "target": {"root": "data/target", "task": "close the microwave", "episodes": [0, 1]},
    "plan": {"path": "PLAN.json"},
    "queries": ["close the microwave"],
    "stages": {"lang": {"frames": 10, "episodes": 2, "prior_fraction": 0.1}},
    "final_stage": "lang",
    "method_stats": {},
    "parameters": {"method": "hsr"},
}


def _run_dir(tmp_path: Path, **changes) -> Path:
    d = tmp_path / "retrieved"
    d.mkdir()
    summ = json.loads(json.dumps(SUMMARY))
    for dotted, value in changes.items():
        *head, last = dotted.split("__")
        obj = summ
        for part in head:
            obj = obj[part]
        obj[last] = value
    (d / "retrieval.json").write_text(json.dumps(summ))
    return d


def test_a_well_formed_retrieval_json_is_read(tmp_path):
    (run,) = find_runs([_run_dir(tmp_path)])
    assert run.method == "hsr" and run.target_task == "close the microwave"


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"prior__root": 123}, "prior.root"),
        ({"target__root": ["x"]}, "target.root"),
        ({"prior": "data/prior"}, "prior"),
        ({"method": None}, "method"),
        ({"stages": []}, "stages"),
        ({"stages__lang": 3}, "stages.lang"),
        ({"stages__lang__frames": "many"}, "stages.lang.frames"),
        ({"target__episodes": [0, "one"]}, "target.episodes[1]"),
        ({"plan__path": 7}, "plan.path"),
        ({"queries": "close it"}, "queries"),
    ],
)
def test_a_bad_field_names_file_and_field(tmp_path, changes, field):
    d = _run_dir(tmp_path, **changes)
    with pytest.raises(DataError) as e:
        find_runs([d])
    assert str(e.value).startswith(f"{d / 'retrieval.json'}: field '{field}'"), str(e.value)


def test_report_cli_says_one_line_for_a_bad_prior_root(tmp_path):
    # prior.root = 123 used to end in "error: TypeError: argument should be a str or an os.PathLike"
    d = _run_dir(tmp_path, prior__root=123)
    r = invoke("report", str(d), "--out", str(tmp_path / "page"))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    assert lines[0] == f"error: {d / 'retrieval.json'}: field 'prior.root' must be a string (got 123)"
