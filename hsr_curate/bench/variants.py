"""The rows of Table I and of the ablations: what each bench ``--methods`` name retrieves and trains.

A :class:`Variant` is a retrieval method (or none), the plan it reads, retrieval overrides and a
training mode. The paper's methods keep their names (``bc``, ``random``, ``all``, ``language``,
``br``, ``iwr``, ``strap``, ``flow``, ``hsr``: the baselines co-train on target ∪ retrieved, HSR
trains two-stage). The ablations are named for what they remove:

- plan ablations (paper Table III): ``hsr-plan-llm`` (the planner alone: no skill set, no
  confidence, no skill gate), ``hsr-plan-llm+skills`` (plans grounded in the skill set, ranked by
  S_sem only), ``hsr-plan-human`` (the task's ground-truth subtasks as the plan — an oracle input);
- component ablations: ``hsr-no-decompose``, ``hsr-no-skill-gate``, ``hsr-no-rerank``,
  ``hsr-cotrain`` (one co-training stage instead of two), and sweeps ``hsr-M<x>`` / ``hsr-F<x>``
  (top-M episodes per subtask, kept frame fraction F);
- budget variants ``<baseline>-matched`` (``br``, ``iwr``, ``strap``, ``flow``): the baseline with
  ``budget: matched``, i.e. as many frames as HSR's |D_lang| + |D_rerank| (docs/BASELINES.md);
- ``<method>-source-actions`` (``hsr`` and the frame-level baselines ``br``, ``iwr``, ``strap``,
  ``flow``): the method's retrieval, trained with ``retrieved_actions: source``: a retrieved frame's
  action-chunk labels come from the prior episode its segment was cut from, not masked at the
  segment's end (frame-level cuts leave segments of 1-2 frames, shorter than the chunk);
- ``oracle``: co-trains on the prior's ground-truth subtask segments (``meta/hsr_sim.json``). It is
  a reference for the benchmark's headroom, not a method: no method reads that file.
- ``oracle-first``: the same, for the target's first subtask only. The prior's demos of a later
  subtask start from a scene's initial state, where the target does its *first* subtask, so under
  the target's instruction they teach the wrong step first; this reference measures what the
  slice without that conflict is worth (docs/RESULTS.md section 4).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field

from hsr_curate.errors import ConfigError

#: the paper's methods, in Table I order (flow is FR)
PAPER_METHODS = ("bc", "random", "all", "language", "flow", "strap", "br", "iwr", "hsr")
BASELINES = tuple(m for m in PAPER_METHODS if m != "hsr")
PLAN_ABLATIONS = ("hsr-plan-llm", "hsr-plan-llm+skills", "hsr-plan-human")
COMPONENT_ABLATIONS = ("hsr-no-decompose", "hsr-no-skill-gate", "hsr-no-rerank", "hsr-cotrain")
ORACLE = "oracle"
ORACLE_FIRST = "oracle-first"
#: frame-level baselines that have a matched-budget variant (``br-matched``, ...)
MATCHED = ("br", "iwr", "strap", "flow")
SOURCE_ACTIONS = "-source-actions"
_SWEEP = re.compile(r"^hsr-([MF])(\d*\.?\d+)$")
_SWEEP_FIELD = {"M": "top_episodes", "F": "keep_frames"}


@dataclass(frozen=True)
class Variant:
    """One row of the table: how to retrieve (if at all), how to plan, how to train."""

    name: str
    method: str | None  # retrieval method; None = no retrieval (BC); "oracle" = ground-truth segments
    train_mode: str
    plan_mode: str = "hsr"  # PLAN.json mode: llm | llm+skills | hsr
    retrieve: dict = field(default_factory=dict)  # RetrieveConfig overrides
    train: dict = field(default_factory=dict)  # TrainConfig overrides
    human_plan: bool = False  # the plan is the task's ground-truth subtask list (oracle input)
    first_subtask_only: bool = False  # oracle: the first subtask's ground-truth segments only

    @property
    def plan_tag(self) -> str:
        """Which plan file the variant reads (``human`` or its plan mode)."""
        return "human" if self.human_plan else self.plan_mode

    @property
    def oracle_input(self) -> bool:
        """Whether the variant reads benchmark ground truth (labelled in every table)."""
        return self.human_plan or self.method == ORACLE


def variant(name: str) -> Variant:
    """The variant called ``name`` (see the module docstring), or a one-line ConfigError."""
    if name == "bc":
        return Variant("bc", None, "bc")
    if name == "hsr":
        return Variant("hsr", "hsr", "two-stage")
    if name == ORACLE:
        return Variant(ORACLE, ORACLE, "cotrain")
    if name == ORACLE_FIRST:
        return Variant(ORACLE_FIRST, ORACLE, "cotrain", first_subtask_only=True)
    if name in BASELINES:
        return Variant(name, name, "cotrain")
    fixed = {
        "hsr-plan-llm": Variant(name, "hsr", "two-stage", plan_mode="llm"),
        "hsr-plan-llm+skills": Variant(name, "hsr", "two-stage", plan_mode="llm+skills"),
        "hsr-plan-human": Variant(name, "hsr", "two-stage", human_plan=True),
        "hsr-no-decompose": Variant(name, "hsr", "two-stage", retrieve={"decompose": False}),
        "hsr-no-skill-gate": Variant(name, "hsr", "two-stage", retrieve={"skill_gate": False}),
        "hsr-no-rerank": Variant(name, "hsr", "two-stage", retrieve={"rerank": False}),
        "hsr-cotrain": Variant(name, "hsr", "cotrain"),
    }
    if name in fixed:
        return fixed[name]
    base = name.removesuffix(SOURCE_ACTIONS)
    if name.endswith(SOURCE_ACTIONS) and base in ("hsr", *MATCHED):
        return dataclasses.replace(variant(base), name=name, train={"retrieved_actions": "source"})
    base = name.removesuffix("-matched")
    if name.endswith("-matched") and base in MATCHED:
        return Variant(name, base, "cotrain", retrieve={"budget": "matched"})
    m = _SWEEP.match(name)
    if m:
        value = float(m.group(2))
        return Variant(name, "hsr", "two-stage", retrieve={_SWEEP_FIELD[m.group(1)]: value})
    known = [*PAPER_METHODS, *PLAN_ABLATIONS, *COMPONENT_ABLATIONS, "hsr-M<x>", "hsr-F<x>",
             *(f"{m}-matched" for m in MATCHED), *(f"{m}{SOURCE_ACTIONS}" for m in ("hsr", *MATCHED)),
             ORACLE, ORACLE_FIRST]  # fmt: skip
    raise ConfigError(f"--methods: unknown method '{name}' (known: {', '.join(known)})")


def variants(methods: list[str], ablations: bool = False) -> list[Variant]:
    """The variants for ``methods`` (in that order), plus every named ablation with ``ablations``."""
    names = list(dict.fromkeys(methods))
    if ablations:
        names += [n for n in (*PLAN_ABLATIONS, *COMPONENT_ABLATIONS) if n not in names]
    return [variant(n) for n in names]
