"""The word lists behind :mod:`hsr_curate.skills.parse` (one place to extend the vocabulary)."""

from __future__ import annotations


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


#: imperative verbs of manipulation; an unknown first word is still read as the verb
VERBS = _words(
    """
    align arrange bring carry close cover cut deposit drag drop empty fetch fill flip fold get give
    grab grasp hand hang hold insert knock lay lift load lower move nudge open pack pick place plug
    poke position pour press pull push put raise reach relocate remove return rotate screw set shake
    shove shut slide sort stack stand stir store stow sweep swing switch take tap throw tilt toss
    transfer turn twist uncover unfold unload unpack unplug unscrew unstack wipe
    """
)
#: verb -> particles that form a phrasal verb with it ("turn on" is one action, "put on" is not)
PHRASAL = {
    "turn": {"on", "off", "up", "down", "over"},
    "switch": {"on", "off"},
    "pick": {"up"},
    "put": {"down", "away", "back"},
    "set": {"down"},
    "lift": {"up"},
    "take": {"out", "off", "up"},
    "knock": {"over", "down"},
    "push": {"down", "in", "over"},
    "pull": {"out", "open", "up"},
    "swing": {"open", "shut"},
    "hang": {"up"},
    "lay": {"down"},
    "stand": {"up"},
    "get": {"out"},
}
#: multi-word relations first, so "on top of" wins over "on"
PREPS = (
    "to the left of",
    "to the right of",
    "to the front of",
    "to the back of",
    "in front of",
    "on top of",
    "at the back of",
    "next to",
    "inside of",
    "out of",
    "off of",
    "on",
    "onto",
    "in",
    "into",
    "inside",
    "to",
    "under",
    "underneath",
    "behind",
    "beside",
    "between",
    "from",
    "near",
    "towards",
    "toward",
    "above",
    "below",
    "over",
    "at",
)
PREP_TOKENS = sorted((tuple(p.split()) for p in PREPS), key=len, reverse=True)
#: synonyms folded for the action text: which verb a writer chose for a transport is style, not skill
VERB_CLASS = {
    "place": "put",
    "move": "put",
    "set": "put",
    "transfer": "put",
    "relocate": "put",
    "bring": "put",
    "carry": "put",
    "deposit": "put",
    "lay": "put",
    "shut": "close",
    "switch on": "turn on",
    "switch off": "turn off",
}
RELATION_CLASS = {
    "into": "in",
    "inside": "in",
    "inside of": "in",
    "onto": "on",
    "on top of": "on",
    "toward": "towards",
}
#: "pull the drawer open", "push the drawer shut": the result names the action
RESULTATIVE = {"open": "open", "shut": "close", "closed": "close"}
#: words that make a noun phrase a direction ("to the left", "toward the back side") not a place
DIRECTIONS = _words(
    """
    back backward backwards center edge forward forwards front left right side
    """
)
#: relations whose modifier-only noun phrase describes the object ("the bowl at the back")
LOCATIVE = frozenset({"at", "on", "in"})
DETERMINERS = _words(
    """
    a all an both each her his its some that the their these this those
    """
)
PRONOUNS = frozenset({"it", "them", "itself"})
#: colour / position words that tell objects apart but are not their identity
MODIFIERS = _words(
    """
    back big black blue bottom brown first front gray green grey large left little middle orange
    other pink purple red right second short small tall third top white yellow
    """
)
#: polarity of an action: (axis, sign); open/close and on/off are otherwise near-identical in embeddings
POLARITY = {
    "open": ("open", 1.0),
    "close": ("open", -1.0),
    "shut": ("open", -1.0),
    "turn on": ("on", 1.0),
    "switch on": ("on", 1.0),
    "turn off": ("on", -1.0),
    "switch off": ("on", -1.0),
    "plug": ("on", 1.0),
    "unplug": ("on", -1.0),
    "pick up": ("up", 1.0),
    "lift": ("up", 1.0),
    "lift up": ("up", 1.0),
    "put down": ("up", -1.0),
    "set down": ("up", -1.0),
    "stack": ("stack", 1.0),
    "unstack": ("stack", -1.0),
}
POLARITY_AXES = ("open", "on", "up", "stack")
#: words before the verb that carry no action ("please open ...", "then close ...")
FILLER = _words(
    """
    also finally first kindly next now please then
    """
)
