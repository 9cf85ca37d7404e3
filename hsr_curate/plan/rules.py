"""An offline, deterministic planner: decompose compound instructions without an LLM.

It handles what LIBERO-10-style instructions are made of: sequential clauses ("X and Y", "X then
Y", "... and close it"), coordinated objects ("put both the A and the B in the basket", "both moka
pots"), pronouns ("turn on the stove and put the pot on it"), and pick-up-then-place as one
transport. It proposes several candidates (stated split, reorderings of independent steps, the
pick/place split, partial merges, the undecomposed instruction), each with a structural prior; when
a skill set is given the prior is multiplied by how well each subtask matches a known skill, so
"against the skill set" decides between merging and splitting.
"""

from __future__ import annotations

import numpy as np

from hsr_curate.plan.backends import Proposal
from hsr_curate.plan.parsing import RawPlan
from hsr_curate.skills.parse import (
    DETERMINERS,
    Clause,
    is_pronoun,
    np_core,
    parse_clause,
    resolve_pronouns,
    split_clauses,
)

PRIOR_SPLIT = 1.0
PRIOR_COORD_SWAP = 0.95
PRIOR_PICK_PLACE_SPLIT = 0.85
PRIOR_SWAP = 0.8
# A merged subtask asks one skill to do the work of several. Each clause boundary a candidate
# erases costs a factor MERGE_PENALTY, so the undecomposed plan of an n-clause instruction gets
# MERGE_PENALTY**(n-1): without it the Π C(s) term (every C <= 1) would favour fewer, vaguer
# subtasks for long instructions, the opposite of what decomposition is for.
MERGE_PENALTY = 0.2


def _singular(word: str) -> str:
    if word.endswith(("xes", "ches", "shes", "sses")):
        return word[:-2]
    return word[:-1] if word.endswith("s") and not word.endswith("ss") else word


def _coordinated(obj: list[str]) -> list[list[str]] | None:
    """ "both the A and the B" -> [the A, the B]; "both moka pots" -> [one moka pot, the other ...]."""
    toks = obj[1:] if obj and obj[0] in ("both", "all") else obj
    if "and" in toks:
        k = toks.index("and")
        left, right = toks[:k], toks[k + 1 :]
        # "the yellow and white mug" is one object: split only when both sides are noun phrases
        if left and right and (right[0] in DETERMINERS or obj[0] == "both"):
            return [left, right]
        return None
    if obj and obj[0] == "both" and len(toks) >= 1:
        core = [t for t in toks if t not in DETERMINERS]
        if core and core[-1].endswith("s"):
            sing = [*core[:-1], _singular(core[-1])]
            return [["one", *sing], ["the", "other", *sing]]
    return None


def _render(c: Clause) -> str:
    return c.text()


def _units(instruction: str) -> tuple[list[list[Clause]], list[bool]]:
    """Subtask units (a unit is one or two clauses) and, per unit, whether it came from a coordination."""
    raw = [parse_clause(t) for t in split_clauses(instruction)]
    clauses = resolve_pronouns(raw)
    # fill an empty relation ("put the bowl inside") with the previous clause's last noun phrase
    for i, c in enumerate(clauses):
        for j, (rel, np_) in enumerate(c.relations):
            if not np_ and i > 0:
                prev = clauses[i - 1]
                c.relations[j] = (rel, list(prev.relations[-1][1] if prev.relations else prev.obj))
    units: list[list[Clause]] = []
    coord: list[bool] = []
    i = 0
    while i < len(clauses):
        c = clauses[i]
        nxt_raw = raw[i + 1] if i + 1 < len(raw) else None
        if nxt_raw is not None and not c.relations and nxt_raw.transport and is_pronoun(nxt_raw.obj):
            units.append([c, clauses[i + 1]])  # pick up X and place it in Y: one transport
            coord.append(False)
            i += 2
            continue
        parts = _coordinated(c.obj)
        if parts:
            for p in parts:
                units.append([Clause(c.verb, p, [(r, list(o)) for r, o in c.relations])])
                coord.append(True)
        else:
            units.append([c])
            coord.append(False)
        i += 1
    return units, coord


def _unit_text(u: list[Clause]) -> str:
    if len(u) == 2:  # keep the pronoun in "pick up the book and place it in the caddy"
        return f"{_render(u[0])} and {u[1].verb} it " + " ".join(
            f"{r} {' '.join(o)}" for r, o in u[1].relations
        )
    return _render(u[0])


def _cores(u: list[Clause]) -> set[str]:
    out = set()
    for c in u:
        for np_ in [c.obj, *[o for _, o in c.relations]]:
            core = np_core(np_)
            if core:
                out.add(core)
    return out


def candidate_plans(instruction: str) -> list[tuple[list[str], float]]:
    """Distinct (subtasks, structural prior) candidates, the stated decomposition first."""
    units, coord = _units(instruction)
    texts = [" ".join(_unit_text(u).split()) for u in units]
    cands: list[tuple[list[str], float]] = [(texts, PRIOR_SPLIT)]
    n = len(units)
    for i in range(n - 1):
        if coord[i] and coord[i + 1]:
            swapped = texts[:i] + [texts[i + 1], texts[i]] + texts[i + 2 :]
            cands.append((swapped, PRIOR_COORD_SWAP))
        elif not (_cores(units[i]) & _cores(units[i + 1])):
            swapped = texts[:i] + [texts[i + 1], texts[i]] + texts[i + 2 :]
            cands.append((swapped, PRIOR_SWAP))
    for i, u in enumerate(units):
        if len(u) == 2:
            split = texts[:i] + [_render(u[0]), _render(u[1])] + texts[i + 1 :]
            cands.append((split, PRIOR_PICK_PLACE_SPLIT))
    if n >= 3:
        for i in range(n - 1):
            cands.append((texts[:i] + [f"{texts[i]} and {texts[i + 1]}"] + texts[i + 2 :], MERGE_PENALTY))
    if n >= 2:
        cands.append(([" ".join(instruction.lower().split()).rstrip(".")], MERGE_PENALTY ** (n - 1)))
    seen, out = set(), []
    for subs, prior in cands:
        key = tuple(subs)
        if key not in seen:
            seen.add(key)
            out.append((subs, prior))
    return out


class RulesPlanner:
    """Deterministic candidates; with a skill set, semantic score = prior x skill fit."""

    name = "rules"
    model = None

    def __init__(self, skillset=None):
        self.skillset = skillset

    def _fit(self, subtasks: list[str]) -> float:
        if self.skillset is None:
            return 1.0
        _, sim = self.skillset.assign(subtasks)
        return float(np.exp(np.mean(np.log(np.clip(sim, 1e-3, 1.0)))))  # geometric mean of matches

    def propose(self, instruction: str, n: int, skills: list[dict] | None = None) -> Proposal:
        scored = [(subs, prior * self._fit(subs)) for subs, prior in candidate_plans(instruction)]
        order = sorted(range(len(scored)), key=lambda i: (-round(scored[i][1], 9), i))[:n]
        plans = [RawPlan(scored[i][0], round(scored[i][1], 6), rank) for rank, i in enumerate(order)]
        return Proposal(plans, [], None, None)
