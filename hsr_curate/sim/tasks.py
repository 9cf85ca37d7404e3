"""The embedded benchmark's suites, as data.

``prior`` mirrors LIBERO-90's role (single-skill and a few two-step tasks over several scenes);
``targets`` mirrors LIBERO-10 (long-horizon composites whose full instructions never occur in the
prior, while every subtask's skill does). Instructions are rendered from several paraphrase
templates per skill, chosen deterministically per task, so that skill clustering has to group
different wordings of the same behaviour.

A task is a ``TaskSpec``: ordered ``subtasks`` (skill family + arguments + instruction), the scene it
runs in, and ``init`` (fixture states at reset, e.g. a drawer that starts open). The world, the
experts and the success predicates read only these specs: no per-task code branches.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cache
from typing import Any, Literal

from hsr_curate.errors import HsrError

SKILLS: tuple[str, ...] = (
    "pick_place",
    "open_drawer",
    "close_drawer",
    "open_door",
    "close_door",
    "turn_on_stove",
    "turn_off_stove",
    "push",
)

#: how each object is called in instructions
OBJECT_NAMES: dict[str, str] = {
    "black_bowl": "black bowl",
    "white_mug": "white mug",
    "red_mug": "red mug",
    "alphabet_soup": "alphabet soup",
    "tomato_sauce": "tomato sauce",
    "cream_cheese": "cream cheese box",
    "butter": "butter",
    "ketchup": "ketchup",
    "pot": "pot",
    "plate": "plate",
    "basket": "basket",
}

#: receptacle -> (relation word, phrase)
RECEPTACLES: dict[str, tuple[str, str]] = {
    "plate": ("on", "the plate"),
    "basket": ("in", "the basket"),
    "stove": ("on", "the stove"),
    "microwave": ("in", "the microwave"),
    "top_drawer": ("in", "the top drawer"),
    "bottom_drawer": ("in", "the bottom drawer"),
}

#: scene -> fixtures and movable objects present (the world builder reads this)
SCENES: dict[str, dict[str, tuple[str, ...]]] = {
    "kitchen_cabinet": {
        "fixtures": ("cabinet", "stove"),
        "objects": ("black_bowl", "butter", "cream_cheese", "pot", "plate"),
    },
    "kitchen_microwave": {
        "fixtures": ("microwave", "stove"),
        "objects": ("white_mug", "red_mug", "pot", "plate", "black_bowl"),
    },
    "living_room": {
        "fixtures": (),
        "objects": ("basket", "alphabet_soup", "tomato_sauce", "cream_cheese", "butter", "ketchup"),
    },
    "study": {
        "fixtures": ("cabinet", "microwave"),
        "objects": ("white_mug", "red_mug", "black_bowl", "butter", "plate"),
    },
}

#: paraphrase templates per skill; {o} object, {r} receptacle phrase, {p} relation, {d} drawer/direction
TEMPLATES: dict[str, tuple[str, ...]] = {
    "pick_place": (
        "put the {o} {p} {r}",
        "pick up the {o} and place it {p} {r}",
        "move the {o} {p}to {r}",
    ),
    "open_drawer": (
        "open the {d} drawer of the cabinet",
        "pull the {d} drawer open",
        "pull open the {d} drawer",
    ),
    "close_drawer": (
        "close the {d} drawer of the cabinet",
        "push the {d} drawer shut",
        "shut the {d} drawer",
    ),
    "open_door": ("open the microwave", "open the door of the microwave", "swing the microwave door open"),
    "close_door": ("close the microwave", "shut the microwave door", "close the door of the microwave"),
    "turn_on_stove": ("turn on the stove", "switch the stove on", "turn the stove burner on"),
    "turn_off_stove": ("turn off the stove", "switch the stove off", "turn the stove burner off"),
    "push": (
        "push the {o} to the {d}",
        "slide the {o} toward the {d} of the table",
        "nudge the {o} to the {d} side",
    ),
}

Direction = Literal["left", "right", "front", "back"]


@dataclass(frozen=True)
class Subtask:
    """One primitive: a skill family plus its arguments; ``instruction`` phrased like a prior task."""

    skill: str
    instruction: str
    obj: str | None = None  # the moved object (pick_place, push)
    target: str | None = None  # receptacle, drawer, "microwave", "stove", or a push direction


@dataclass(frozen=True)
class TaskSpec:
    """A task of a suite. ``skills`` holds one ground-truth family label per subtask, in order."""

    name: str
    instruction: str
    scene: str
    subtasks: tuple[Subtask, ...]
    init: tuple[tuple[str, str], ...] = field(default=())  # (fixture, "open"|"on"); else closed/off

    @property
    def skills(self) -> tuple[str, ...]:
        return tuple(s.skill for s in self.subtasks)

    @property
    def skill(self) -> str:
        """The family of a single-skill task (the first subtask's for composites)."""
        return self.subtasks[0].skill

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["skills"] = list(self.skills)
        d["subtasks"] = [asdict(s) for s in self.subtasks]
        d["init"] = dict(self.init)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TaskSpec:
        return cls(
            name=d["name"],
            instruction=d["instruction"],
            scene=d["scene"],
            subtasks=tuple(Subtask(**s) for s in d["subtasks"]),
            init=tuple(sorted(dict(d.get("init", {})).items())),
        )


def render(skill: str, variant: int = 0, obj: str | None = None, target: str | None = None) -> str:
    """The instruction for one subtask with paraphrase template ``variant`` (mod the template count)."""
    templates = TEMPLATES[skill]
    t = templates[variant % len(templates)]
    o = OBJECT_NAMES.get(obj or "", obj or "")
    p, r = RECEPTACLES.get(target or "", ("", ""))
    d = (target or "").replace("_drawer", "")
    return t.format(o=o, p=p, r=r, d=d)


def subtask(skill: str, obj: str | None = None, target: str | None = None, variant: int = 0) -> Subtask:
    return Subtask(skill=skill, instruction=render(skill, variant, obj, target), obj=obj, target=target)


# ---- the prior suite: (scene, skill, obj, target, init) rows; two-step rows join two primitives ---------
_PRIOR_ROWS: tuple[tuple[str, tuple[tuple[str, str | None, str | None], ...], tuple[str, ...]], ...] = (
    # kitchen_cabinet
    ("kitchen_cabinet", (("open_drawer", None, "top_drawer"),), ()),
    ("kitchen_cabinet", (("open_drawer", None, "bottom_drawer"),), ()),
    ("kitchen_cabinet", (("close_drawer", None, "top_drawer"),), ("top_drawer",)),
    ("kitchen_cabinet", (("close_drawer", None, "bottom_drawer"),), ("bottom_drawer",)),
    ("kitchen_cabinet", (("turn_on_stove", None, "stove"),), ()),
    ("kitchen_cabinet", (("turn_off_stove", None, "stove"),), ("stove",)),
    ("kitchen_cabinet", (("pick_place", "pot", "stove"),), ()),
    ("kitchen_cabinet", (("pick_place", "black_bowl", "plate"),), ()),
    ("kitchen_cabinet", (("pick_place", "butter", "plate"),), ()),
    ("kitchen_cabinet", (("pick_place", "black_bowl", "top_drawer"),), ("top_drawer",)),
    ("kitchen_cabinet", (("pick_place", "cream_cheese", "bottom_drawer"),), ("bottom_drawer",)),
    ("kitchen_cabinet", (("push", "cream_cheese", "left"),), ()),
    ("kitchen_cabinet", (("push", "butter", "right"),), ()),
    # kitchen_microwave
    ("kitchen_microwave", (("open_door", None, "microwave"),), ()),
    ("kitchen_microwave", (("close_door", None, "microwave"),), ("microwave",)),
    ("kitchen_microwave", (("turn_on_stove", None, "stove"),), ()),
    ("kitchen_microwave", (("turn_off_stove", None, "stove"),), ("stove",)),
    ("kitchen_microwave", (("pick_place", "white_mug", "plate"),), ()),
    ("kitchen_microwave", (("pick_place", "red_mug", "plate"),), ()),
    ("kitchen_microwave", (("pick_place", "black_bowl", "microwave"),), ("microwave",)),
    ("kitchen_microwave", (("pick_place", "pot", "plate"),), ()),
    ("kitchen_microwave", (("push", "pot", "left"),), ()),
    ("kitchen_microwave", (("pick_place", "black_bowl", "stove"),), ()),
    # living_room
    ("living_room", (("pick_place", "alphabet_soup", "basket"),), ()),
    ("living_room", (("pick_place", "tomato_sauce", "basket"),), ()),
    ("living_room", (("pick_place", "ketchup", "basket"),), ()),
    ("living_room", (("pick_place", "butter", "basket"),), ()),
    ("living_room", (("push", "alphabet_soup", "right"),), ()),
    ("living_room", (("push", "ketchup", "left"),), ()),
    ("living_room", (("push", "tomato_sauce", "back"),), ()),
    # study
    ("study", (("open_drawer", None, "top_drawer"),), ()),
    ("study", (("open_door", None, "microwave"),), ()),
    ("study", (("close_door", None, "microwave"),), ("microwave",)),
    ("study", (("close_drawer", None, "bottom_drawer"),), ("bottom_drawer",)),
    ("study", (("pick_place", "white_mug", "plate"),), ()),
    ("study", (("pick_place", "butter", "top_drawer"),), ("top_drawer",)),
    ("study", (("pick_place", "black_bowl", "plate"),), ()),
    ("study", (("push", "red_mug", "right"),), ()),
    # two-step tasks (skills the targets compose, in other combinations)
    (
        "kitchen_cabinet",
        (("open_drawer", None, "bottom_drawer"), ("pick_place", "butter", "bottom_drawer")),
        (),
    ),
    ("kitchen_microwave", (("open_door", None, "microwave"), ("pick_place", "white_mug", "microwave")), ()),
    ("living_room", (("pick_place", "ketchup", "basket"), ("push", "butter", "right")), ()),
    (
        "study",
        (("pick_place", "red_mug", "microwave"), ("close_drawer", None, "top_drawer")),
        ("microwave", "top_drawer"),
    ),
    ("kitchen_cabinet", (("turn_on_stove", None, "stove"), ("pick_place", "black_bowl", "plate")), ()),
)


def _init(fixtures: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """Fixtures listed in a row start open (drawers, microwave) or on (stove)."""
    return tuple(sorted((f, "on" if f == "stove" else "open") for f in fixtures))


def _join(parts: list[str]) -> str:
    return " and ".join(parts)


def _prior() -> list[TaskSpec]:
    tasks: list[TaskSpec] = []
    counters: dict[str, int] = {}
    for scene, steps, init in _PRIOR_ROWS:
        subs = []
        for skill, obj, target in steps:
            v = counters.get(skill, 0)
            counters[skill] = v + 1
            subs.append(subtask(skill, obj, target, variant=v))
        instruction = _join([s.instruction for s in subs])
        name = f"{scene}__" + "__".join(_slug(s) for s in subs)
        tasks.append(TaskSpec(name, instruction, scene, tuple(subs), _init(init)))
    return tasks


def _slug(s: Subtask) -> str:
    return "_".join(x for x in (s.skill, s.obj, s.target) if x)


def _t(name: str, instruction: str, scene: str, subs: list[Subtask], init: tuple[str, ...] = ()) -> TaskSpec:
    return TaskSpec(name, instruction, scene, tuple(subs), _init(init))


def _targets() -> list[TaskSpec]:
    s = subtask
    return [
        _t(
            "soup_and_cream_cheese_in_basket",
            "put both the alphabet soup and the cream cheese box in the basket",
            "living_room",
            [s("pick_place", "alphabet_soup", "basket"), s("pick_place", "cream_cheese", "basket")],
        ),
        _t(
            "tomato_sauce_and_butter_in_basket",
            "put both the tomato sauce and the butter in the basket",
            "living_room",
            [s("pick_place", "tomato_sauce", "basket"), s("pick_place", "butter", "basket")],
        ),
        _t(
            "stove_on_and_pot_on_stove",
            "turn on the stove and put the pot on it",
            "kitchen_cabinet",
            [s("turn_on_stove", None, "stove"), s("pick_place", "pot", "stove")],
        ),
        _t(
            "white_mug_in_microwave_and_close",
            "put the white mug in the microwave and close it",
            "kitchen_microwave",
            [s("pick_place", "white_mug", "microwave"), s("close_door", None, "microwave")],
            ("microwave",),
        ),
        _t(
            "bowl_in_top_drawer_and_close",
            "put the black bowl in the top drawer and close it",
            "kitchen_cabinet",
            [s("pick_place", "black_bowl", "top_drawer"), s("close_drawer", None, "top_drawer")],
            ("top_drawer",),
        ),
        _t(
            "mugs_on_plate_and_in_microwave",
            "put the red mug on the plate and put the white mug in the microwave",
            "study",
            [s("pick_place", "red_mug", "plate"), s("pick_place", "white_mug", "microwave")],
            ("microwave",),
        ),
        _t(
            "open_microwave_mug_inside_close",
            "open the microwave and put the red mug in the microwave and close it",
            "kitchen_microwave",
            [
                s("open_door", None, "microwave"),
                s("pick_place", "red_mug", "microwave"),
                s("close_door", None, "microwave"),
            ],
        ),
        _t(
            "butter_in_drawer_close_and_stove_on",
            "open the top drawer and put the butter in it and close it and turn on the stove",
            "kitchen_cabinet",
            [
                s("open_drawer", None, "top_drawer"),
                s("pick_place", "butter", "top_drawer"),
                s("close_drawer", None, "top_drawer"),
                s("turn_on_stove", None, "stove"),
            ],
        ),
        _t(
            "stove_off_and_pot_on_plate",
            "turn off the stove and put the pot on the plate",
            "kitchen_microwave",
            [s("turn_off_stove", None, "stove"), s("pick_place", "pot", "plate")],
            ("stove",),
        ),
        _t(
            "push_ketchup_and_soup_in_basket",
            "push the ketchup to the right and put the alphabet soup in the basket",
            "living_room",
            [s("push", "ketchup", "right"), s("pick_place", "alphabet_soup", "basket")],
        ),
    ]


@cache
def _suites() -> dict[str, tuple[TaskSpec, ...]]:
    prior = tuple(_prior())
    targets = tuple(_targets())
    seen = {t.instruction for t in prior}
    assert not any(t.instruction in seen for t in targets), "a target instruction occurs in the prior"
    return {"prior": prior, "targets": targets}


SUITES: tuple[str, ...] = ("prior", "targets")


def get_suite(name: str) -> list[TaskSpec]:
    """The tasks of suite ``name`` ("prior" or "targets"), in a fixed order."""
    suites = _suites()
    if name not in suites:
        raise HsrError(f"--suite: unknown suite '{name}' (choose from {', '.join(SUITES)})")
    return list(suites[name])


def get_task(suite: str, name: str) -> TaskSpec:
    for t in get_suite(suite):
        if t.name == name:
            return t
    # no flag named: sim generate spells it --tasks, sim eval and sim show --task
    raise HsrError(f"no task '{name}' in suite '{suite}' (list them: hsr-curate sim tasks --suite {suite})")


def select_tasks(suite: str, names: list[str] | None) -> list[TaskSpec]:
    """All tasks of ``suite`` or the named subset (order of the suite)."""
    tasks = get_suite(suite)
    if not names:
        return tasks
    for n in names:
        get_task(suite, n)
    wanted = set(names)
    return [t for t in tasks if t.name in wanted]
