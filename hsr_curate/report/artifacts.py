"""The artifacts a report reads: retrieval outputs, the plan and skills they name, and where they are.

Only files other stages wrote: ``retrieval.json``, ``manifest.parquet``, ``behavior_scores.parquet``
(when the method scored behaviour), the ``PLAN.json`` that ``retrieval.json`` names and the skills
dir that PLAN.json names. Paths inside them are stored as the user typed them, often relative to
the directory ``retrieve`` ran in, so :func:`locate` tries the current directory first and then the
retrieval dir and its parents; an explicit override (``--prior``, ``--target``, ``--plan``,
``--skills``) always wins.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pandas as pd

from hsr_curate.errors import DataError, HsrError

SCORES_FILE = "behavior_scores.parquet"  # written by retrieve (hsr_curate.retrieve.base.SCORES_FILE)


def read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DataError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from e
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object")
    return data


def locate(recorded: str | None, near: list[Path], want: str = "any") -> Path | None:
    """Where a path recorded in an artifact is now: as is (absolute or from the cwd), else beside
    each of ``near`` and their parents. ``want`` = ``dir`` / ``file`` / ``any``. None: not found."""
    if not recorded:
        return None
    p = Path(recorded).expanduser()
    ok = {"dir": Path.is_dir, "file": Path.is_file, "any": Path.exists}[want]
    if p.is_absolute():
        return p if ok(p) else None
    if ok(p):
        return p
    seen = set()
    for base in near:
        for d in [base.resolve(), *base.resolve().parents]:
            if d in seen:
                continue
            seen.add(d)
            if ok(d / p):
                return d / p
    return None


@dataclass
class Run:
    """One retrieval output directory (one method, one target task)."""

    dir: Path
    summary: dict

    @property
    def method(self) -> str:
        return str(self.summary.get("method", "?"))

    @property
    def target_task(self) -> str:
        return str((self.summary.get("target") or {}).get("task", ""))

    @property
    def final_stage(self) -> str:
        return str(self.summary.get("final_stage") or "lang")

    @property
    def first_stage(self) -> str:
        """The first retrieval set (HSR's D_lang, or a single-set method's one set)."""
        return str(next(iter(self.summary.get("stages") or {}), None) or self.final_stage)

    @property
    def queries(self) -> list[str]:
        return list(self.summary.get("queries") or [])

    @property
    def per_query(self) -> list[dict]:
        return list((self.summary.get("method_stats") or {}).get("per_query") or [])

    @property
    def score_facts(self) -> dict | None:
        return (self.summary.get("method_stats") or {}).get("behavior_scores")

    @property
    def parameters(self) -> dict:
        return dict(self.summary.get("parameters") or {})

    @cached_property
    def manifest(self) -> pd.DataFrame:
        f = self.dir / "manifest.parquet"
        if not f.is_file():
            raise DataError(f"{f}: not found (a retrieve output has manifest.parquet beside retrieval.json)")
        df = pd.read_parquet(f)
        for c in ("episode_index", "from_frame", "to_frame", "stage", "task"):
            if c not in df.columns:
                raise DataError(f"{f}: column '{c}' missing")
        df["stage"] = df["stage"].astype(str)
        df["task"] = df["task"].astype(str)
        return df

    def rows(self, stage: str | None = None) -> pd.DataFrame:
        """Manifest rows of ``stage`` (default: the final stage)."""
        m = self.manifest
        return m[m["stage"] == (stage or self.final_stage)].reset_index(drop=True)

    @cached_property
    def scores(self) -> pd.DataFrame | None:
        f = self.dir / SCORES_FILE
        return pd.read_parquet(f) if f.is_file() else None


def find_runs(paths: list[Path]) -> list[Run]:
    """Retrieval dirs under ``paths``: each path itself, or its ``<task-slug>/`` children."""
    runs = []
    for p in map(Path, paths):
        if (p / "retrieval.json").is_file():
            dirs = [p]
        else:
            dirs = sorted(c.parent for c in p.glob("*/retrieval.json"))
            if not dirs:
                raise HsrError(f"{p}: no retrieval.json (not a retrieve output)")
        for d in dirs:
            summ = read_json(d / "retrieval.json")
            check_retrieval(summ, d / "retrieval.json")
            runs.append(Run(d, summ))
    return runs


_TYPES = {"string": str, "object": dict, "list": list, "integer": int, "number": (int, float)}


def _field(summ: dict, dotted: str, kind: str, f: Path, required: bool = False) -> object:
    """``summ``'s value at ``dotted`` if it is ``kind`` (or absent/null, unless ``required``)."""
    obj: object = summ
    for part in dotted.split("."):
        obj = obj.get(part) if isinstance(obj, dict) else None
    if obj is None:
        if required:
            raise DataError(f"{f}: field '{dotted}' missing")
        return None
    if isinstance(obj, bool) or not isinstance(obj, _TYPES[kind]):
        raise DataError(f"{f}: field '{dotted}' must be a {kind} (got {obj!r:.60})")
    return obj


def check_retrieval(summ: dict, f: Path) -> None:
    """The fields of ``retrieval.json`` the report reads, checked where the file is read, so a
    hand-edited or truncated one is one line naming the file and field, not a ``TypeError`` later."""
    _field(summ, "method", "string", f, required=True)
    for part in ("prior", "target"):
        _field(summ, part, "object", f, required=True)
        _field(summ, f"{part}.root", "string", f)
    _field(summ, "prior.frames", "integer", f)
    _field(summ, "target.task", "string", f)
    for i, e in enumerate(_field(summ, "target.episodes", "list", f) or []):
        if isinstance(e, bool) or not isinstance(e, int):
            raise DataError(f"{f}: field 'target.episodes[{i}]' must be an integer (got {e!r:.60})")
    for name, st in _field(summ, "stages", "object", f, required=True).items():
        if not isinstance(st, dict):
            raise DataError(f"{f}: field 'stages.{name}' must be an object (got {st!r:.60})")
        for key, kind in (("frames", "integer"), ("episodes", "integer"), ("prior_fraction", "number")):
            _field(summ, f"stages.{name}.{key}", kind, f)
    _field(summ, "plan", "object", f)
    _field(summ, "plan.path", "string", f)
    _field(summ, "final_stage", "string", f)
    for i, q in enumerate(_field(summ, "queries", "list", f) or []):
        if not isinstance(q, str):
            raise DataError(f"{f}: field 'queries[{i}]' must be a string (got {q!r:.60})")
    for key in ("method_stats", "parameters"):
        _field(summ, key, "object", f)


def labels(runs: list[Run]) -> list[str]:
    """A distinct display name per run: the method, or ``method (dir)`` when methods repeat."""
    methods = [r.method for r in runs]
    return [r.method if methods.count(r.method) == 1 else f"{r.method} ({r.dir.name})" for r in runs]


@dataclass
class Located:
    """Where the report found the datasets and files a run names (None: not found)."""

    prior: Path | None
    target: Path | None
    plan_file: Path | None
    skills_dir: Path | None
    notes: list[str]


def locate_inputs(
    run: Run,
    prior: Path | None = None,
    target: Path | None = None,
    plan: Path | None = None,
    skills: Path | None = None,
) -> Located:
    """Find the prior, target, PLAN.json and skills dir of ``run`` (overrides first)."""
    notes = []
    near = [run.dir]

    def find(override: Path | None, recorded: str | None, what: str, want: str) -> Path | None:
        if override is not None:
            if not Path(override).exists():
                raise HsrError(f"{override}: {what} not found")
            return Path(override)
        got = locate(recorded, near, want)
        if got is None and recorded:
            notes.append(f"{what} '{recorded}' (recorded in {run.dir.name}/retrieval.json) not found")
        return got

    prior_p = find(prior, (run.summary.get("prior") or {}).get("root"), "prior dataset", "dir")
    target_p = find(target, (run.summary.get("target") or {}).get("root"), "target dataset", "dir")
    plan_p = find(plan, (run.summary.get("plan") or {}).get("path"), "plan", "file")
    skills_p = None
    if skills is not None:
        skills_p = find(skills, None, "skills dir", "dir")
    elif plan_p is not None:
        rec = read_json(plan_p).get("skills_dir")
        skills_p = locate(rec, [plan_p.parent, run.dir], "dir")
        if skills_p is None and rec:
            notes.append(f"skills dir '{rec}' (recorded in {plan_p}) not found")
    return Located(prior_p, target_p, plan_p, skills_p, notes)
