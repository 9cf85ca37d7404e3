import pytest

from hsr_curate.skills.parse import action_text, head_noun, parse, polarity, split_clauses


@pytest.mark.parametrize(
    "text,expected",
    [
        ("turn on the stove", "turn on stove"),
        ("switch the stove off", "turn off stove"),
        ("pull the bottom drawer open", "open drawer"),
        ("push the bottom drawer shut", "close drawer"),
        ("open the top drawer of the cabinet", "open drawer"),
        ("put the black bowl at the back on the plate", "put something on something"),
        ("pick up the book and place it in the back compartment of the caddy", "put something in something"),
        ("move the butter onto the plate", "put something on something"),
        ("push the cream cheese box to the left", "push something to left"),
        ("turn on the stove and put the moka pot on it", "turn on stove and put something on something"),
    ],
)
def test_action_text_masks_objects_and_keeps_the_action(text, expected):
    assert action_text(text) == expected


def test_and_inside_an_object_name_does_not_split():
    assert len(split_clauses("put the yellow and white mug on the right plate")) == 1
    assert len(split_clauses("put the yellow and white mug in the microwave and close it")) == 2


def test_parse_relations_and_heads():
    (c,) = parse("put the black bowl in the bottom drawer of the cabinet")
    assert c.verb == "put" and head_noun(c.obj) == "bowl"
    assert c.relations[0][0] == "in" and head_noun(c.relations[0][1]) == "drawer"


def test_polarity_separates_antonyms():
    assert polarity("open the microwave")["open"] == 1.0
    assert polarity("shut the microwave door")["open"] == -1.0
    assert polarity("turn off the stove")["on"] == -1.0
    assert polarity("put the bowl on the plate") == dict.fromkeys(polarity("x"), 0.0)
