"""A small, dependency-free parser for imperative robot instructions.

Why: sentence embeddings of whole instructions follow the *objects and scene* ("the black bowl",
"the cabinet") more than the verb, so open/close and turn on/off sit at cosine ~0.9 and K-means
groups by object. To cluster by *skill* we need the action part of an instruction: verbs, their
particles and the spatial relation, with incidental objects masked. The same parse lets the rules
planner split compound instructions and resolve "it". No POS tagger is installed here, so this is
a lexicon plus the fact that imperatives start with a verb; unknown verbs still work in first
position and after "and"/"then".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache

from hsr_curate.skills.lexicon import (
    DETERMINERS,
    DIRECTIONS,
    FILLER,
    LOCATIVE,
    MODIFIERS,
    PHRASAL,
    POLARITY,
    POLARITY_AXES,
    PREP_TOKENS,
    PRONOUNS,
    RELATION_CLASS,
    RESULTATIVE,
    VERB_CLASS,
    VERBS,
)

_TOKEN = re.compile(r"[a-z0-9]+(?:['’][a-z]+)?|[,;]")


def tokenize(text: str) -> list[str]:
    return _TOKEN.findall(text.lower())


@dataclass
class Clause:
    """One action: ``verb`` (with particle), a direct ``obj`` and ``(relation, object)`` pairs."""

    verb: str
    obj: list[str] = field(default_factory=list)
    relations: list[tuple[str, list[str]]] = field(default_factory=list)

    @property
    def transport(self) -> bool:
        """Moves something somewhere: the moved object is incidental to the skill."""
        return bool(self.relations) and bool(self.obj) and self.verb not in ("open", "close", "shut")

    def text(self) -> str:
        parts = [self.verb, *self.obj]
        for rel, o in self.relations:
            parts += [rel, *o]
        return " ".join(parts)


def _match_prep(tokens: list[str], i: int) -> tuple[str, int] | None:
    for p in PREP_TOKENS:
        if tuple(tokens[i : i + len(p)]) == p:
            return " ".join(p), len(p)
    return None


def _is_clause_start(tokens: list[str], i: int) -> bool:
    return i < len(tokens) and tokens[i] in VERBS


def split_clauses(text: str) -> list[list[str]]:
    """Token lists, one per action; "and"/"then"/"," split only when a verb follows.

    So "put the yellow and white mug on the plate" stays one clause and "... and close it" splits.
    """
    tokens = tokenize(text)
    clauses: list[list[str]] = [[]]
    i = 0
    while i < len(tokens):
        t = tokens[i]
        if t in ("and", "then", ",", ";"):
            j = i + 1
            while j < len(tokens) and tokens[j] in ("and", "then", ","):
                j += 1
            if clauses[-1] and _is_clause_start(tokens, j):
                clauses.append([])
                i = j
                continue
        clauses[-1].append(t)
        i += 1
    out = []
    for c in clauses:
        while len(c) > 1 and c[0] in FILLER:
            c = c[1:]
        if c:
            out.append(c)
    return out


def parse_clause(tokens: list[str]) -> Clause:
    """Verb (+ particle), object noun phrase, then relations with their noun phrases.

    A relation whose noun phrase is only modifiers ("at the back", "on the left", "in the middle")
    describes the previous noun phrase, not a destination, and is folded back into it.
    """
    if not tokens:
        return Clause(verb="")
    verb, i = tokens[0], 1
    parts = PHRASAL.get(verb, set())
    if i < len(tokens) and tokens[i] in parts:
        verb, i = f"{verb} {tokens[i]}", i + 1
    rest = tokens[i:]
    if rest and rest[-1] in parts and " " not in verb:  # a trailing particle: "turn the stove on"
        verb, rest = f"{verb} {rest[-1]}", rest[:-1]
    if verb.split()[-1] in RESULTATIVE:  # "pull open the drawer"
        verb = RESULTATIVE[verb.split()[-1]]
    elif rest and rest[-1] in RESULTATIVE and len(rest) > 1:  # "push the drawer shut"
        verb, rest = RESULTATIVE[rest[-1]], rest[:-1]
    segments: list[tuple[str, list[str]]] = [("", [])]
    j = 0
    while j < len(rest):
        m = _match_prep(rest, j)
        if m is not None and (j > 0 or segments[-1][0]):
            segments.append((m[0], []))
            j += m[1]
            continue
        segments[-1][1].append(rest[j])
        j += 1
    merged: list[tuple[str, list[str]]] = []
    for rel, np_ in segments:
        only_mods = all(t in DETERMINERS or t in MODIFIERS for t in np_)
        if merged and rel in LOCATIVE and np_ and only_mods:
            merged[-1][1].extend([*rel.split(), *np_])
        else:
            merged.append((rel, np_))
    return Clause(verb=verb, obj=merged[0][1], relations=merged[1:])


def parse(text: str) -> list[Clause]:
    return [parse_clause(c) for c in split_clauses(text)]


def _last_np(c: Clause) -> list[str]:
    for _, np_ in reversed(c.relations):
        if np_ and not is_direction(np_):
            return np_
    return c.obj


def is_pronoun(np_tokens: list[str]) -> bool:
    return len(np_tokens) == 1 and np_tokens[0] in PRONOUNS


def resolve_pronouns(clauses: list[Clause]) -> list[Clause]:
    """Replace "it"/"them" by the last noun phrase of the previous clause.

    "put the bowl in the drawer and close it" -> close the drawer; "turn on the stove and put the
    pot on it" -> on the stove; "pick up the book and place it in ..." -> place the book.
    """
    out: list[Clause] = []
    for c in clauses:
        prev = _last_np(out[-1]) if out else []
        obj = list(prev) if is_pronoun(c.obj) and prev else list(c.obj)
        rels = [(r, list(prev) if is_pronoun(np_) and prev else list(np_)) for r, np_ in c.relations]
        out.append(Clause(verb=c.verb, obj=obj, relations=rels))
    return out


def np_core(np_tokens: list[str]) -> str:
    """The identifying part of a noun phrase: no determiners or colour/position modifiers, no "of ..."."""
    toks = list(np_tokens)
    for k, t in enumerate(toks):  # "drawer of the cabinet", "book on the left"
        if t == "of" or (k > 0 and _match_prep(toks, k) is not None):
            toks = toks[:k]
            break
    core = [t for t in toks if t not in DETERMINERS and t not in MODIFIERS and t not in PRONOUNS]
    return " ".join(core)


def is_direction(np_tokens: list[str]) -> bool:
    """ "the left", "the right of the table", "the back side": a direction, not a receptacle."""
    toks = np_tokens[: np_tokens.index("of")] if "of" in np_tokens else np_tokens
    core = [t for t in toks if t not in DETERMINERS]
    return bool(core) and all(t in DIRECTIONS or t in MODIFIERS for t in core)


def direction_words(np_tokens: list[str]) -> str:
    toks = np_tokens[: np_tokens.index("of")] if "of" in np_tokens else np_tokens
    return " ".join(t for t in toks if t not in DETERMINERS)


def head_noun(np_tokens: list[str]) -> str:
    core = np_core(np_tokens).split()
    return core[-1] if core else ""


@lru_cache(maxsize=1 << 18)
def action_text(text: str) -> str:
    """The skill part of an instruction, objects masked: what the robot *does*.

    Transport clauses keep verb and relation ("put something on something"): which object moves is
    incidental. Clauses without a destination keep the object's core ("open drawer", "turn on
    stove"), because there the object *is* the mechanism.
    """
    out = []
    raw = parse(text)
    clauses = resolve_pronouns(raw)
    for k, c in enumerate(clauses):
        if not c.verb:
            continue
        nxt = raw[k + 1] if k + 1 < len(raw) else None
        # "pick up the book and place it in ...": the pick-up belongs to the transport that follows
        feeds_transport = nxt is not None and nxt.transport and is_pronoun(nxt.obj)
        verb = VERB_CLASS.get(c.verb, c.verb)
        if feeds_transport and not c.relations:
            continue  # "pick up X and place it in Y" is one transport: put something in something
        if c.transport:
            words = [verb, "something"] + [
                f"{RELATION_CLASS.get(rel, rel)} {direction_words(o) if is_direction(o) else 'something'}"
                for rel, o in c.relations
            ]
        else:
            obj = np_core(c.obj) or ("it" if c.obj else "")
            words = [verb, obj] + [
                f"{RELATION_CLASS.get(r, r)} {np_core(o) or 'something'}" for r, o in c.relations
            ]
        out.append(" ".join(w for w in words if w))
    return " and ".join(out) if out else text.lower().strip()


def polarity(text: str) -> dict[str, float]:
    """Mean sign per axis over the clauses (open +1 / close -1, on +1 / off -1, ...)."""
    return dict(zip(POLARITY_AXES, _polarity(text), strict=True))


@lru_cache(maxsize=1 << 18)
def _polarity(text: str) -> tuple[float, ...]:
    acc = dict.fromkeys(POLARITY_AXES, 0.0)
    clauses = parse(text)
    for c in clauses:
        hit = POLARITY.get(c.verb) or POLARITY.get(c.verb.split()[0] if c.verb else "")
        if hit:
            acc[hit[0]] += hit[1]
    n = max(len(clauses), 1)
    return tuple(acc[a] / n for a in POLARITY_AXES)
