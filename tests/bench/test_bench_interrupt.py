"""Ctrl-C of ``bench``: its OUT is a resumable cache (bench_config.json, then each finished step), so
an interrupt keeps it, and the one line must say so rather than "nothing written"."""

from __future__ import annotations

from _helpers import invoke


def test_interrupted_bench_says_it_kept_the_resumable_dir(monkeypatch, tmp_path):
    import hsr_curate.bench.runner as runner

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.Bench, "run", interrupted)
    out = tmp_path / "b"
    r = invoke("bench", "--preset", "tiny", "--out", str(out))
    assert r.exit_code == 130
    line = r.stderr.strip().splitlines()[-1]
    assert (
        line
        == f"interrupted; kept the resumable dir {out} (its finished steps: rerun the same command to resume)"
    )
    assert (out / "bench_config.json").is_file()  # kept: a rerun resumes from the dir
