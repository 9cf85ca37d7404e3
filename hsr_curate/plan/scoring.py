"""Plan scoring (HSR §IV-A): Score(p) = S_sem(p) · Π_j C(s(u_j)).

S_sem is the planner's semantic score normalised to (0, 1] by the best candidate's (a scale change
does not change the ranking but makes scores comparable across planners); each subtask u_j is mapped
to its nearest skill s(u_j) with :meth:`SkillSet.assign`, whose confidence C comes from ``score``
(1.0 while unscored). Ties are broken by the planner's own order, so the result is deterministic.
"""

from __future__ import annotations

from hsr_curate.plan.parsing import RawPlan

EPS = 1e-6
MODES = ("llm", "llm+skills", "hsr")


def normalise_semantic(scores: list[float]) -> list[float]:
    """Each score / the largest, floored at EPS: values in (0, 1], the best plan at 1."""
    vals = [max(float(s), 0.0) for s in scores]
    top = max(vals, default=0.0)
    if top <= 0:
        return [1.0] * len(vals)
    return [max(v / top, EPS) for v in vals]


def score_plans(plans: list[RawPlan], skillset=None, use_confidence: bool = True) -> list[dict]:
    """PLAN.json plan dicts, best first; ``use_confidence=False`` (modes llm, llm+skills) ranks by S_sem."""
    sem = normalise_semantic([p.semantic_score if p.semantic_score is not None else 0.0 for p in plans])
    out = []
    for p, s in zip(plans, sem, strict=True):
        subtasks = []
        prod = 1.0
        if skillset is not None:
            idx, sim = skillset.assign(p.subtasks)
        for j, text in enumerate(p.subtasks):
            st: dict = {
                "instruction": text,
                "skill_index": None,
                "skill_similarity": None,
                "confidence": None,
            }
            if skillset is not None:
                st["skill_index"] = int(idx[j])
                st["skill_similarity"] = round(float(sim[j]), 6)
                if use_confidence:
                    c = skillset.confidence(int(idx[j]))
                    st["confidence"] = c
                    prod *= c
            subtasks.append(st)
        score = s * prod if use_confidence else s
        out.append(
            {"subtasks": subtasks, "semantic_score": round(s, 6), "score": round(score, 6), "_key": p.index}
        )
    out.sort(key=lambda d: (-d["score"], -d["semantic_score"], d["_key"]))
    for d in out:
        del d["_key"]
    return out
