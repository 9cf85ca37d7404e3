"""Tolerant reading of a planner's reply: fenced or loose JSON, odd shapes, missing scores.

A model's output is never trusted to be well formed. Everything that can be repaired is (a missing
score, numbered subtasks, ``steps`` instead of ``subtasks``), everything else is rejected with a
reason that ends up in PLAN.json; nothing here raises on bad model output.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

_FENCE = re.compile(r"```(?:json|JSON)?\s*\n?(.*?)```", re.S)
_TRAILING_COMMA = re.compile(r",\s*([}\]])")
_NUMBERING = re.compile(r"^\s*(?:\d+[.)]|[-*•]|step\s*\d+\s*[:.)-])\s*", re.I)
PLAN_KEYS = ("subtasks", "steps", "plan", "actions", "subgoals")
SCORE_KEYS = ("score", "semantic_score", "confidence", "probability", "likelihood")
TEXT_KEYS = ("instruction", "subtask", "text", "step", "action", "description")


@dataclass
class RawPlan:
    """A candidate as the planner proposed it (before skills and confidences)."""

    subtasks: list[str]
    semantic_score: float | None
    index: int  # position in the planner's reply: the deterministic tie-breaker
    repairs: list[str] = field(default_factory=list)


def _balanced(text: str, start: int) -> str | None:
    """The JSON value starting at ``text[start]`` ('{' or '['), brackets matched outside strings."""
    stack, in_str, esc = [], False, False
    pairs = {"{": "}", "[": "]"}
    for i in range(start, len(text)):
        ch = text[i]
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
            continue
        if ch == '"':
            in_str = True
        elif ch in pairs:
            stack.append(pairs[ch])
        elif ch in "}]":
            if not stack or stack.pop() != ch:
                return None
            if not stack:
                return text[start : i + 1]
    return None


def _loads(s: str) -> Any:
    for attempt in (s, _TRAILING_COMMA.sub(r"\1", s)):
        try:
            return json.loads(attempt)
        except (json.JSONDecodeError, ValueError):
            continue
    return None


def extract_json(text: str) -> Any:
    """The first JSON object/array in ``text``: whole, fenced, or embedded in prose; else None."""
    if not isinstance(text, str) or not text.strip():
        return None
    candidates = [text.strip(), *[m.strip() for m in _FENCE.findall(text)]]
    for c in candidates:
        v = _loads(c)
        if isinstance(v, dict | list):
            return v
    for i, ch in enumerate(text):
        if ch in "{[":
            block = _balanced(text, i)
            if block is not None:
                v = _loads(block)
                if isinstance(v, dict | list):
                    return v
    return None


def _subtask_text(x: Any) -> str | None:
    if isinstance(x, str):
        return _NUMBERING.sub("", x).strip().rstrip(".").strip() or None
    if isinstance(x, dict):
        for k in TEXT_KEYS:
            if isinstance(x.get(k), str):
                return _subtask_text(x[k])
    if isinstance(x, int | float) and not isinstance(x, bool):
        return None
    return None


def _score(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(str(v).strip().rstrip("%")) / (
            100.0 if isinstance(v, str) and v.strip().endswith("%") else 1.0
        )
    except ValueError:
        return None
    return f if math.isfinite(f) and f >= 0 else None


def _plan_items(obj: Any) -> list[Any]:
    if isinstance(obj, dict):
        for k in ("plans", "candidates", "candidate_plans", "options"):
            if isinstance(obj.get(k), list):
                return obj[k]
        if any(k in obj for k in PLAN_KEYS):
            return [obj]
        return []
    if isinstance(obj, list):
        if obj and all(isinstance(x, str) for x in obj):
            return [obj]  # one plan given as a bare list of subtasks
        return obj
    return []


def _norm_key(subtasks: list[str]) -> tuple[str, ...]:
    return tuple(" ".join(s.lower().split()) for s in subtasks)


def parse_plans(text_or_obj: Any, max_plans: int | None = None) -> tuple[list[RawPlan], list[dict]]:
    """(usable plans, rejected ``{"index", "reason", "raw"}``) from a reply string or parsed JSON."""
    obj = extract_json(text_or_obj) if isinstance(text_or_obj, str) else text_or_obj
    rejected: list[dict] = []
    if obj is None:
        snippet = str(text_or_obj)[:200]
        return [], [{"index": None, "reason": "no JSON found in the planner reply", "raw": snippet}]
    items = _plan_items(obj)
    if not items:
        return [], [{"index": None, "reason": "JSON has no list of plans", "raw": json.dumps(obj)[:200]}]
    plans: list[RawPlan] = []
    seen: dict[tuple[str, ...], int] = {}
    for i, item in enumerate(items):
        repairs: list[str] = []
        if isinstance(item, list):
            raw_subs, score = item, None
        elif isinstance(item, dict):
            raw_subs = next((item[k] for k in PLAN_KEYS if isinstance(item.get(k), list)), None)
            score = next((_score(item[k]) for k in SCORE_KEYS if k in item), None)
            if raw_subs is None:
                rejected.append(
                    {"index": i, "reason": "plan has no list of subtasks", "raw": json.dumps(item)[:200]}
                )
                continue
        else:
            rejected.append(
                {"index": i, "reason": f"plan is a {type(item).__name__}", "raw": str(item)[:200]}
            )
            continue
        subs = [_subtask_text(s) for s in raw_subs]
        if any(s is None for s in subs):
            repairs.append(f"dropped {sum(s is None for s in subs)} empty or non-text subtask(s)")
        subs = [s for s in subs if s]
        if not subs:
            rejected.append({"index": i, "reason": "empty plan", "raw": json.dumps(item)[:200]})
            continue
        key = _norm_key(subs)
        if key in seen:
            rejected.append(
                {"index": i, "reason": f"duplicate of plan {seen[key]}", "raw": json.dumps(item)[:200]}
            )
            continue
        seen[key] = i
        if score is None:
            repairs.append("missing or invalid score")
        plans.append(RawPlan(subs, score, i, repairs))
    present = [p.semantic_score for p in plans if p.semantic_score is not None]
    fill = min(present) if present else 1.0  # a plan without a score is no better than the worst scored one
    for p in plans:
        if p.semantic_score is None:
            p.semantic_score = fill
    if max_plans is not None and len(plans) > max_plans:
        for p in plans[max_plans:]:
            rejected.append({"index": p.index, "reason": f"beyond the {max_plans} requested", "raw": None})
        plans = plans[:max_plans]
    return plans, rejected
