"""The retrieval report on the embedded benchmark: how long `hsr-curate report` takes, how big the
page is, and whether it renders cleanly in a real headless browser — at the embedded prior's size
and on a ≥100k-frame prior.

Runs the README's "one stage at a time" pipeline (cached in --work): sim generate prior + target
(white_mug_in_microwave_and_close, 5 demos), cluster, score, plan, retrieve with hsr, language and
br; then times `hsr-curate report OUT_hsr OUT_language OUT_br` as a user runs it (a fresh process,
Python start-up included; median of --repeats) and loads the page in headless Chromium over the
DevTools pipe (hsr_curate/report/browser.py): console errors, undecoded images, the plan table and
the skill map. With --scale-frames N it also merges copies of the prior into one of >= N frames,
retrieves with hsr there and reports that page's size and time (thumbnails and samples are capped,
so the page should not grow with the prior).

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/report_page.py [--episodes-per-task 5]
        [--scale-frames 100000] [--screenshot docs/img/report.png]

Needs Debian's chromium (installed with apt-get when missing and running as root). Numbers depend
on machine load: say how loaded the machine was when you quote them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

HSR = str(Path(sys.executable).with_name("hsr-curate"))
TASK = "white_mug_in_microwave_and_close"
INSTRUCTION = "put the white mug in the microwave and close it"
GOAL_S = 10.0


def sh(*args: str, quiet: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run([HSR, *args], capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"error: hsr-curate {' '.join(args)} failed:\n{res.stderr[-2000:]}")
    if not quiet:
        print(res.stdout.strip())
    return res


def pipeline(work: Path, prior: Path, score_steps: int, methods: list[str], tag: str) -> list[Path]:
    """cluster → score → plan → retrieve each method (each step skipped when its output exists)."""
    target = work / "target"
    if not target.exists():
        sh(
            "sim",
            "generate",
            "--suite",
            "targets",
            "--tasks",
            TASK,
            "--episodes-per-task",
            "5",
            "--out",
            str(target),
        )
    skills, plan = work / f"skills{tag}", work / f"PLAN{tag}.json"
    extra = ["--config", str(work / "fast.yaml")] if tag else []
    if not (skills / "skills.json").exists():  # skills: score's output; the clustering beside it
        clustered = work / f"skills{tag}-clustered"
        sh("cluster", str(prior), "--k", "10", "--out", str(clustered), "--overwrite")
        sh(
            "score",
            str(prior),
            "--skills",
            str(clustered),
            "--out",
            str(skills),
            "--steps",
            str(score_steps),
            *extra,
        )
    if not plan.exists():
        sh("plan", INSTRUCTION, "--skills", str(skills), "--out", str(plan))
    outs = []
    for m in methods:
        out = work / f"ret{tag}_{m}"
        if not (out / "retrieval.json").exists():
            sh(
                "retrieve",
                "--prior",
                str(prior),
                "--target",
                str(target),
                "--plan",
                str(plan),
                "--method",
                m,
                "--out",
                str(out),
                "--overwrite",
                *extra,
            )
        outs.append(out)
    return outs


def time_report(outs: list[Path], dest: Path, repeats: int) -> dict:
    walls, inner = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = sh("report", *map(str, outs), "--out", str(dest), "--json")
        walls.append(time.perf_counter() - t0)
        inner.append(json.loads(res.stdout)["seconds"])
    size = (dest / "index.html").stat().st_size
    return {
        "wall_s": statistics.median(walls),
        "wall_min_s": min(walls),
        "build_s": statistics.median(inner),
        "mb": size / 1e6,
    }


def ensure_chromium() -> None:
    from hsr_curate.report.browser import find_chromium

    if find_chromium() is not None:
        return
    if os.geteuid() != 0:
        sys.exit("error: chromium not found; install it (Debian: sudo apt-get install -y chromium)")
    print("installing Debian's chromium (apt-get install -y chromium) ...", flush=True)
    subprocess.run(
        ["apt-get", "install", "-y", "-qq", "chromium"],
        check=True,
        stdout=subprocess.DEVNULL,
        env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
    )


def screenshots(html: Path, png: Path) -> None:
    """The README's pictures: the top of the page (header, plan, skill map) and one subtask."""
    from PIL import Image

    from hsr_curate.report.browser import check_page

    png.parent.mkdir(parents=True, exist_ok=True)
    top, sub = png.with_name(png.stem + "-top.tmp.png"), png.with_name(png.stem + "-retrieved.png")
    check_page(html, shots={top: None, sub: "details.method .query"})
    im = Image.open(top).convert("RGB")
    im.crop((0, 0, im.width, min(im.height, 2050))).save(png, optimize=True)
    Image.open(sub).convert("RGB").save(sub, optimize=True)
    top.unlink()
    print(
        f"screenshots: {png} ({png.stat().st_size / 1e3:.0f} kB), {sub} ({sub.stat().st_size / 1e3:.0f} kB)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "hsr-report-bench")
    ap.add_argument(
        "--episodes-per-task", type=int, default=5, help="prior episodes per task (bench demo: 5)"
    )
    ap.add_argument("--score-steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scale-frames", type=int, default=100_000, help="also a prior of >= N frames (0: skip)")
    ap.add_argument("--screenshot", type=Path, default=None, help="write the README screenshots here")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    from hsr_curate.report.browser import check_page

    ensure_chromium()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    prior = work / f"prior{args.episodes_per_task}"
    if not prior.exists():
        t0 = time.perf_counter()
        sh(
            "sim",
            "generate",
            "--suite",
            "prior",
            "--episodes-per-task",
            str(args.episodes_per_task),
            "--out",
            str(prior),
        )
        print(f"generated the embedded prior in {time.perf_counter() - t0:.0f} s")
    outs = pipeline(work, prior, args.score_steps, ["hsr", "language", "br"], "")
    rows = []
    dest = work / "report"
    t = time_report(outs, dest, args.repeats)
    chk = check_page(dest / "index.html")
    frames = json.loads((outs[0] / "retrieval.json").read_text())["prior"]["frames"]
    rows.append({"case": "embedded prior, 3 methods", "prior_frames": frames, **t, **_chk(chk)})
    if args.screenshot:
        screenshots(dest / "index.html", args.screenshot)

    if args.scale_frames:
        big = work / f"prior{args.episodes_per_task}_x{args.scale_frames}"
        if not big.exists():
            from hsr_curate.data import merge_datasets, open_dataset

            src = open_dataset(prior)
            copies = -(-args.scale_frames // src.num_frames)
            t0 = time.perf_counter()
            merge_datasets([src] * copies, big, repo_id="local/prior_big")
            print(f"merged {copies} copies of the prior into {big.name} in {time.perf_counter() - t0:.0f} s")
        # the report is measured here, not the VAE or the score finetune: keep those cheap
        (work / "fast.yaml").write_text("score:\n  use_images: false\nretrieve:\n  vae_epochs: 2\n")
        big_outs = pipeline(work, big, args.score_steps, ["hsr"], "_big")
        d2 = work / "report_big"
        t = time_report(big_outs, d2, args.repeats)
        chk = check_page(d2 / "index.html")
        frames = json.loads((big_outs[0] / "retrieval.json").read_text())["prior"]["frames"]
        rows.append({"case": "merged prior, hsr", "prior_frames": frames, **t, **_chk(chk)})

    print(
        f"\n{'case':<28}{'prior frames':>13}{'report wall s':>15}{'in-process s':>14}{'page MB':>9}"
        f"{'images':>8}{'broken':>8}{'errors':>8}  plan rows / map points"
    )
    for r in rows:
        print(
            f"{r['case']:<28}{r['prior_frames']:>13,}{r['wall_s']:>15.2f}{r['build_s']:>14.2f}{r['mb']:>9.2f}"
            f"{r['images']:>8}{r['broken']:>8}{r['errors']:>8}  {r['plan_rows']} / {r['skill_map_points']}"
        )
    print(f"goal: <= {GOAL_S:.0f} s wall on 2 cores, < 5 MB; load average now {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    bad = [r for r in rows if r["errors"] or r["broken"] or not r["plan_rows"] or not r["skill_map_points"]]
    if bad:
        sys.exit(f"error: the page did not render cleanly: {bad}")


def _chk(c: dict) -> dict:
    if c["errors"]:
        print("page errors:", *c["errors"], sep="\n  ")
    return {
        "images": c["images"],
        "broken": len(c["broken"]),
        "errors": len(c["errors"]),
        "plan_rows": c["plan_rows"],
        "skill_map_points": c["skill_map_points"],
    }


if __name__ == "__main__":
    if shutil.which(HSR) is None and not Path(HSR).exists():
        sys.exit(f"error: {HSR} not found (run from the project venv)")
    main()
