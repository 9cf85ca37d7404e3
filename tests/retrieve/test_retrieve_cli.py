"""The verbs through Typer: retrieve --json --report, report, encode."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

from _helpers import invoke
from typer.testing import CliRunner

from hsr_curate.cli import app
from hsr_curate.retrieve.pipeline import RetrieveResult


def _run(args):
    res = CliRunner().invoke(app, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


def _cfg(tmp_path):
    p = tmp_path / "run.yaml"
    p.write_text("retrieve:\n  vae_epochs: 2\n  vae_hidden: 32\n  top_episodes: 0.25\n")
    return str(p)


def test_retrieve_report_and_encode(synth, tmp_path):
    cfg = _cfg(tmp_path)
    outs = []
    for method in ("hsr", "language", "random"):
        out = tmp_path / method
        args = [
            "retrieve",
            "--prior",
            str(synth["prior"]),
            "--target",
            str(synth["target"]),
            "--plan",
            str(synth["plan"]),
            "--method",
            method,
            "--config",
            cfg,
            "--no-copy",
            "--out",
            str(out),
            "--json",
        ]
        if method == "hsr":
            args.append("--report")
        res = json.loads(_run(args).stdout)
        assert list(res) == [f.name for f in fields(RetrieveResult)]  # --json is the stage's result
        assert res["out"] == str(out) and (res["report"] is not None) == (method == "hsr")
        assert res["tasks"][0]["method"] == method
        outs.append(str(out))
    assert (tmp_path / "hsr" / "report" / "index.html").is_file()
    rep = json.loads(_run(["report", *outs, "--out", str(tmp_path / "rep"), "--json"]).stdout)
    assert [r["method"] for r in rep["runs"]] == ["hsr", "language", "random"]
    assert all(r["precision"] is None for r in rep["runs"])  # no --ground-truth: none read
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "What was retrieved" in html and "open the drawer" in html
    assert Path(rep["html"]) == tmp_path / "rep" / "index.html"
    enc = json.loads(_run(["encode", str(synth["prior"]), "--config", cfg, "--json"]).stdout)
    assert enc["cached"] is True  # retrieve already trained it with the same config


def test_cli_error_is_one_line(synth, tmp_path):
    res = CliRunner().invoke(
        app,
        [
            "retrieve",
            "--prior",
            str(synth["prior"]),
            "--target",
            str(synth["target"]),
            "--method",
            "nope",
            "--out",
            str(tmp_path / "x"),
        ],
    )
    assert res.exit_code != 0


def test_budget_and_strap_feature_flags(synth, tmp_path):
    base = ["retrieve", "--prior", str(synth["prior"]), "--target", str(synth["target"]), "--plan"]
    base += [str(synth["plan"]), "--config", _cfg(tmp_path), "--no-copy", "--json"]
    res = json.loads(
        _run([*base, "--method", "br", "--budget", "matched", "--out", str(tmp_path / "m")]).stdout
    )
    st = res["tasks"][0]
    assert st["method_stats"]["budget_basis"] == "hsr_matched" and st["stages"]["br"]["frames"] == 180 + 54
    res = invoke(*base, "--method", "strap", "--strap-features", "images", "--out", str(tmp_path / "s"))
    err = res.stderr.strip().splitlines()
    assert (
        res.exit_code == 2 and len(err) == 1 and "meta/info.json: no camera feature" in err[0]
    )  # no cameras
    assert not (tmp_path / "s").exists()
    bad = invoke(*base, "--method", "br", "--budget", "half", "--out", str(tmp_path / "b"))
    assert bad.exit_code == 2 and "budget" in bad.stderr
