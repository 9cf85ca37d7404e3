"""Success predicates: one per skill family, over the simulator state, composed per task.

A composite task succeeds when its subtasks' predicates became true in order (latched, so "open
the drawer ... and close it" can count the opening) and, at the end, every subtask's predicate
still holds unless a later subtask deliberately undid it (close after open, on after off).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from hsr_curate.sim.tasks import Subtask, TaskSpec
from hsr_curate.sim.world import (
    DOOR_OPEN,
    DRAWER_IN,
    DRAWER_TRAVEL,
    KNOB_TRAVEL,
    MW_HALF,
    OBJECTS,
    STOVE_HALF,
)

PUSH_MIN = 0.07  # metres an object must travel along the push direction
DIRECTIONS: dict[str, tuple[float, float]] = {
    "left": (-1.0, 0.0),
    "right": (1.0, 0.0),
    "front": (0.0, -1.0),
    "back": (0.0, 1.0),
}
_UNDO = {
    "open_drawer": "close_drawer",
    "close_drawer": "open_drawer",
    "open_door": "close_door",
    "close_door": "open_door",
    "turn_on_stove": "turn_off_stove",
    "turn_off_stove": "turn_on_stove",
}


class SimState(Protocol):
    """What predicates read: body poses, joint values, the grasped body, initial positions."""

    attached: str | None

    def body_pos(self, name: str) -> np.ndarray: ...
    def joint(self, name: str) -> float: ...
    def init_pos(self, name: str) -> np.ndarray: ...


def in_receptacle(s: SimState, obj: str, rec: str) -> bool:
    """``obj`` rests on/in ``rec`` (not held)."""
    if s.attached == obj:
        return False
    p = s.body_pos(obj)
    r = s.body_pos(rec if rec != "stove" else "stove")
    d = p - r
    if rec == "plate":
        return bool(np.hypot(d[0], d[1]) < 0.06 and 0.003 < d[2] < 0.05)
    if rec == "basket":
        hx, hy, _ = OBJECTS["basket"].size
        return bool(abs(d[0]) < hx - 0.01 and abs(d[1]) < hy - 0.01 and -0.01 < d[2] < 0.06)
    if rec == "stove":
        return bool(np.hypot(d[0], d[1]) < 0.06 and 2 * STOVE_HALF[2] - 0.005 < d[2] < 0.06)
    if rec == "microwave":
        hx, hy, hz = MW_HALF
        return bool(abs(d[0]) < hx - 0.01 and abs(d[1]) < hy and -0.005 < d[2] < hz)
    if rec.endswith("_drawer"):
        ix, iy, iz = DRAWER_IN
        return bool(abs(d[0]) < ix and abs(d[1]) < iy and -0.005 < d[2] < 2 * iz)
    raise ValueError(f"unknown receptacle {rec}")


def pushed(s: SimState, obj: str, direction: str) -> bool:
    if s.attached == obj:
        return False
    p, p0 = s.body_pos(obj), s.init_pos(obj)
    dx, dy = DIRECTIONS[direction]
    along = (p[0] - p0[0]) * dx + (p[1] - p0[1]) * dy
    return bool(along >= PUSH_MIN and abs(p[2] - p0[2]) < 0.02)


def subtask_done(s: SimState, sub: Subtask) -> bool:
    """Whether ``sub``'s goal holds in the current state."""
    k, t = sub.skill, sub.target or ""
    if k == "pick_place":
        return in_receptacle(s, sub.obj or "", t)
    if k == "push":
        return pushed(s, sub.obj or "", t)
    if k == "open_drawer":
        return s.joint(f"{t}_slide") > 0.8 * DRAWER_TRAVEL
    if k == "close_drawer":
        return s.joint(f"{t}_slide") < 0.02
    if k == "open_door":
        return s.joint("microwave_hinge") > 0.8 * DOOR_OPEN
    if k == "close_door":
        return s.joint("microwave_hinge") < 0.1
    if k == "turn_on_stove":
        return s.joint("stove_knob_slide") > 0.7 * KNOB_TRAVEL
    if k == "turn_off_stove":
        return s.joint("stove_knob_slide") < 0.3 * KNOB_TRAVEL
    raise ValueError(f"unknown skill {k}")


def final_checks(task: TaskSpec) -> list[int]:
    """Indices of subtasks whose goal must still hold at the end (not undone by a later one)."""
    keep = []
    for i, sub in enumerate(task.subtasks):
        undone = any(
            later.target == sub.target and later.skill == _UNDO.get(sub.skill)
            for later in task.subtasks[i + 1 :]
        )
        if not undone:
            keep.append(i)
    return keep


class Progress:
    """Latches subtasks in order; ``success`` once all latched and the final checks hold."""

    def __init__(self, task: TaskSpec) -> None:
        self.task = task
        self.stage = 0
        self._final = final_checks(task)

    def update(self, s: SimState) -> bool:
        subs = self.task.subtasks
        while self.stage < len(subs) and subtask_done(s, subs[self.stage]):
            self.stage += 1
        return self.stage == len(subs) and all(subtask_done(s, subs[i]) for i in self._final)
