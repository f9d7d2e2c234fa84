"""The compositional reader: corpora read as meant, polarity safety, one object detector, exact old readings."""

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crux_mj.errors import InstructionError
from crux_mj.language.interpret import parse_instruction
from crux_mj.language.judging import agrees, forbidden, polarity_errors, visit_sequences
from crux_mj.language.lexicon import phrase_at, split_words
from crux_mj.language.objects import find_objects
from crux_mj.language.reading import explain_instruction, read_instruction
from crux_mj.language.speaker import construction_weights
from crux_mj.language.tasks import INSTRUCTION_TEMPLATES, render_instruction
from crux_mj.logic.formulas import atoms, parse_formula
from crux_mj.world.layout import object_labels

DATA = Path(__file__).parent / "data"


def corpus(name):
    return [json.loads(line) for line in (DATA / name).read_text(encoding="utf-8").splitlines() if line.strip()]


def verdicts(items):
    """Each item judged: (item, top right, intended among the readings, polarity errors of the top, refusal)."""
    out = []
    for item in items:
        labels = tuple(item["objects"])
        meant = [parse_formula(item["intended"])] + [parse_formula(f) for f in item.get("also_acceptable", [])]
        try:
            readings = read_instruction(item["instruction"], labels)
        except InstructionError as e:
            out.append((item, False, False, (), str(e)))
            continue
        top = readings[0].goal
        right = any(agrees(top, m, labels) for m in meant)
        among = any(agrees(r.goal, m, labels) for r in readings for m in meant)
        out.append((item, right, among, polarity_errors(top, meant[0], labels), ""))
    return out


def test_the_blind_corpus_development_part_reads_as_meant_with_no_polarity_error():
    # 238 items written blind (/work/blind/dev.jsonl); the held-out quarter is measured once, by the lead
    items = corpus("blind_dev.jsonl")
    assert len(items) == 238
    judged = verdicts(items)
    strict = sum(agrees(read_instruction(i["instruction"], tuple(i["objects"]))[0].goal, parse_formula(i["intended"]), tuple(i["objects"])) for i, *_ in judged)  # fmt: skip
    right = sum(r for _, r, *_ in judged)
    print(f"blind dev: {right}/{len(items)} top readings as meant ({strict} on the intended reading alone)")
    assert [i["id"] for i, *_, p, _ in judged if p] == []  # no polarity error on any item
    for (
        item,
        r,
        among,
        _,
        refused,
    ) in judged:  # every miss is a refusal naming a word, or has the meaning among its readings
        assert r or among or re.search(r"'[^']+'", refused), item["id"]
    assert right == len(items), [i["id"] for i, r, *_ in judged if not r]  # the level reached: every item


def test_the_later_blind_corpora_read_at_the_level_reached():
    # 310, 300, 282 and 228 items written blind (/work/blind2 to 5); each held-out quarter was measured once, when
    # the reader was done: 71/78, 57/75, 65/71 and 54/57. All parts were then open to development; these are the
    # levels reached, with no polarity error.
    for name, n, level in (
        ("blind2_dev.jsonl", 232, 229),
        ("blind2_heldout.jsonl", 78, 75),
        ("blind3_dev.jsonl", 225, 217),
        ("blind3_heldout.jsonl", 75, 70),
        ("blind4_dev.jsonl", 211, 204),
        ("blind4_heldout.jsonl", 71, 70),
        ("blind5_dev.jsonl", 171, 167),
        ("blind5_heldout.jsonl", 57, 56),
    ):
        items = corpus(name)
        assert len(items) == n
        judged = verdicts(items)
        right = sum(r for _, r, *_ in judged)
        print(f"{name}: {right}/{n} top readings as meant")
        assert [i["id"] for i, *_, p, _ in judged if p] == []
        assert right >= level, [i["id"] for i, r, *_ in judged if not r]


def test_the_reviewers_attempts_to_break_the_new_rules_find_no_polarity_error():
    # 464 instructions a reviewer wrote to break the reader's newer rules, each reading fixed before running it;
    # 44 were polarity errors when written. A polarity error counts only against every acceptable reading.
    items = corpus("review_cases_2.jsonl")
    assert len(items) == 464
    right, errors = 0, []
    for item in items:
        labels = "".join(item["objects"])
        meant = [parse_formula(f) for f in [item["intended"], *item.get("also_acceptable", [])]]
        try:
            top = read_instruction(item["instruction"], labels)[0].goal
        except InstructionError:
            continue
        right += any(agrees(top, m, labels) for m in meant)
        if all(polarity_errors(top, m, labels) for m in meant):
            errors.append(item["id"])
    assert errors == []
    assert right >= 377  # the level reached


@pytest.mark.parametrize(
    "name",
    [
        "review_cases.jsonl",
        "reader_cases.jsonl",
        "reader_cases_2.jsonl",
        "reader_cases_3.jsonl",
        "reader_cases_4.jsonl",
        "reader_cases_5.jsonl",
        "reader_cases_6.jsonl",
        "reader_cases_7.jsonl",
        "reader_cases_8.jsonl",
    ],
)
def test_the_review_cases_and_our_own_corpora_read_as_meant(name):
    judged = verdicts(corpus(name))
    misses = [(i["id"], i["instruction"], refused) for i, r, _, _, refused in judged if not r]
    assert misses == []
    assert [i["id"] for i, *_, p, _ in judged if p] == []


def test_the_review_cases_cover_the_table_of_the_hardening_issue():
    table = [i for i in corpus("review_cases.jsonl") if i["source"].startswith("issue 24")]
    assert len(table) >= 15
    assert {"Visit A after B after C.", "Don't go to A, B or C.", "Take a look at C."} <= {
        i["instruction"] for i in table
    }


def test_the_speaker_phrasings_and_the_papers_templates_read_exactly_as_before():
    # formulas as text, weights to the last bit, and order: reproduce and the ambiguity study depend on them
    for item in corpus("reading_snapshot.jsonl"):
        got = [[str(r.goal), r.weight] for r in read_instruction(item["instruction"], tuple(item["labels"]))]
        assert got == item["readings"], item["instruction"]


@pytest.mark.parametrize(
    "text,labels,objects",
    [
        ("Take a look at C.", "ABC", ("C",)),
        ("I want you to visit A, then B.", "ABC", ("A", "B")),
        ("go to b then c", "ABC", ("B", "C")),
        ("go to a then b", "ABC", ("A", "B")),
        ("take a look at c", "ABC", ("C",)),
        ("A visit to B is all I ask.", "ABC", ("B",)),
        ("A good plan: visit A first, then B.", "ABC", ("A", "B")),
        ("A and B, then C.", "ABC", ("A", "B", "C")),
        ("A is off limits; go to B.", "ABC", ("A", "B")),
        ("a) B b) C", "ABC", ("B", "C")),
        ("1. A 2. C", "ABC", ("A", "C")),
        ("DO NOT GO TO A. go to c.", "ABC", ("A", "C")),
        ("I must visit A.", "ABC", ("A",)),
        ("Visit H, then I, then J.", "ABCDEFGHIJ", ("H", "I", "J")),
        ("I need you to go to I.", "ABCDEFGHIJ", ("I",)),
    ],
)
def test_one_detector_finds_the_objects_for_the_baseline_and_the_reader(text, labels, objects):
    found = find_objects(split_words(text), labels)
    assert tuple(dict.fromkeys(found[i] for i in sorted(found))) == objects
    assert parse_instruction(text, labels) == objects
    assert {o for r in read_instruction(text, labels) for o in atoms(r.goal)} == set(objects)


@pytest.mark.parametrize("text,word", [("Visit D.", "'D'"), ("go to d then a", "'d'"), ("Go to Q, then A.", "'Q'")])
def test_an_object_not_in_the_arena_is_refused_by_both_with_its_name(text, word):
    for read in (parse_instruction, read_instruction):
        with pytest.raises(InstructionError, match=word):
            read(text, "ABC")


def test_the_baseline_parse_of_every_template_is_the_order_of_first_mention():
    rng = np.random.default_rng(0)
    for n in range(1, 27):
        labels = object_labels(n)
        for _ in range(4):
            order = tuple(labels[i] for i in rng.permutation(n))
            for t in range(len(INSTRUCTION_TEMPLATES)):
                assert parse_instruction(render_instruction(order, t), labels) == order


_UNKNOWN = st.text(alphabet="bcdfgklmnprstvwxz", min_size=5, max_size=9).filter(
    lambda w: phrase_at([w], 0, set())[0] == "UNKNOWN"
)


@settings(max_examples=60, deadline=None)
@given(word=_UNKNOWN, template=st.sampled_from(["{w} C and go to A.", "Go to A, then {w} C.", "C is {w}; go to A.", "Please {w} the C, and reach A."]))  # fmt: skip
def test_a_word_the_reader_does_not_know_next_to_an_object_is_refused_naming_it(word, template):
    with pytest.raises(InstructionError, match=re.escape(repr(word))):
        read_instruction(template.format(w=word), "ABC")


@pytest.mark.parametrize(
    "negation",
    [
        "Never touch", "Avoid", "Keep clear of", "Stay out of", "Steer clear of", "You must not enter", "Skip",
        "Do not go to", "Don\u2019t touch", "Stay away from", "Bypass", "Go around", "Under no circumstances visit",
        "Refrain from visiting", "Keep off", "Do not, ever, touch", "Give a wide berth to", "Never, ever visit",
    ],
)  # fmt: skip
def test_every_known_negation_forbids_its_object_in_every_reading(negation):
    for text in (f"{negation} C and go to A.", f"Go to A, then B; {negation.lower()} C."):
        for r in read_instruction(text, "ABC"):
            assert "C" in forbidden(r.goal, "ABC") and "A" not in forbidden(r.goal, "ABC"), (text, str(r.goal))


@pytest.mark.parametrize(
    "text",
    ["C is off limits; go to A.", "C must not be touched. Go to A.", "Neither C nor B may be touched; go to A.",
     "Go to A; C and B are both out of bounds.", "C: do not visit. A: visit.", "Leave C alone and go to A.",
     "Touching C is prohibited. Reach A.", "B is off limits, C too. Go to A.", "Ensure that C is never visited while you travel to A.",
     "Do not touch C when you go to A.", "Make sure C never gets visited; go to A."],
)  # fmt: skip
def test_a_negation_said_behind_its_object_forbids_it(text):
    for r in read_instruction(text, "ABC"):
        assert "C" in forbidden(r.goal, "ABC") and "A" not in forbidden(r.goal, "ABC"), str(r.goal)


@pytest.mark.parametrize("text", ["Visit B, and never.", "Never - and I mean it - go to C.", "Visit A. Not."])
def test_a_negation_no_object_takes_is_refused_not_dropped(text):
    with pytest.raises(InstructionError, match="cannot tell"):
        read_instruction(text, "ABC")


@pytest.mark.parametrize(
    "text",
    ["Make sure you don't miss B.", "Never forget to touch B.", "It is not allowed to skip B.", "Avoid skipping B."],
)
def test_a_negative_word_after_a_negation_asks_for_the_object(text):
    (reading,) = read_instruction(text, "ABC")
    assert agrees(reading.goal, parse_formula("F B"), "ABC")


@pytest.mark.parametrize(
    "text,order",
    [
        ("Visit C before A.", "CA"), ("Visit C prior to A.", "CA"), ("Visit C ahead of A.", "CA"),
        ("Visit C earlier than A.", "CA"), ("C precedes A.", "CA"), ("C comes before A.", "CA"),
        ("Prior to visiting A, visit C.", "CA"), ("Before A, visit C.", "CA"), ("Ahead of visiting A, touch C.", "CA"),
        ("Visit A after C.", "CA"), ("Visit A later than C.", "CA"), ("A comes after C.", "CA"), ("A follows C.", "CA"),
        ("After C, visit A.", "CA"), ("Once you have visited C, visit A.", "CA"), ("Having touched C, go to A.", "CA"),
        ("Visit A once you have been to C.", "CA"), ("Go to A when you are done with C.", "CA"),
        ("Upon reaching C, go to A.", "CA"), ("Visit A following C.", "CA"), ("Go to A via C.", "CA"),
        ("Reach A by way of C.", "CA"), ("Go to A, passing through C on the way.", "CA"),
        ("Reach A; it must be preceded by a visit to C.", "CA"), ("Touch A, but C has to come earlier.", "CA"),
        ("Visit A only once it has been to C.", "CA"), ("Go to A after, and only after, visiting C.", "CA"),
        ("C is followed by A.", "CA"),
    ],
)  # fmt: skip
def test_relation_words_order_their_objects_the_right_way_round(text, order):
    top = read_instruction(text, "ABC")[0].goal
    first, then = order
    loose, strict = f"F({first} & F {then})", f"F({first} & F {then}) & !{then} U {first}"  # "only after" is strict
    assert any(agrees(top, parse_formula(f), "ABC") for f in (loose, strict)), str(top)


@pytest.mark.parametrize(
    ("text", "meant"),
    [
        ("Go A to C or B to C.", "F((A | B) & F C)"),
        ("Move from A to D or C to B.", "F(A & F D) | F(C & F B)"),
        ("Go through A or C into B.", "F((A | C) & F B)"),  # one route with a choice of way: no split
        ("Go to A or B to C.", "F((A | B) & F C)"),
    ],
)
def test_an_or_between_two_routes_joins_the_routes_not_their_objects(text, meant):
    # "A to C or B to C" once grouped "C or B", and read A, then C or B, then C
    assert agrees(read_instruction(text, "ABCD")[0].goal, parse_formula(meant), "ABCD")


def test_a_conjunction_between_a_verb_and_its_object_is_refused_not_skipped():
    # "going though C" (for "through"): skipping the word would read "Enter A, going to C" and invert the order
    with pytest.raises(InstructionError, match="'though'"):
        read_instruction("Enter A by going though C.", "ABC")
    assert read_instruction("Make for B, though A is to be avoided.", "ABC")[0].goal == parse_formula("F B & G !A")


def test_new_ambiguities_are_weighed_by_the_speaker_model():
    w = construction_weights()
    readings = read_instruction("Visit A, B and C.", "ABC")
    assert [r.weight for r in readings] == sorted(w["and"].values(), reverse=True)
    assert agrees(readings[0].goal, parse_formula("F A & F B & F C"), "ABC")  # any order is the heavier reading
    readings = read_instruction("Drop by B or drop by C.", "ABC")
    assert [r.weight for r in readings] == [w["or"]["inclusive"], w["or"]["exclusive"]]


@pytest.mark.parametrize(
    "text,words",
    [
        ("Visit A before B, and B before A.", "circle"),
        ("Visit A, then avoid A.", "contradictory"),
        ("Visit A after.", "after"),
        ("Please go somewhere nice.", "no object"),
    ],
)
def test_impossible_instructions_are_refused_with_a_reason(text, words):
    with pytest.raises(InstructionError, match=words):
        read_instruction(text, "ABC")


def test_not_said_twice_still_says_not():
    (reading,) = read_instruction("Don't, under no circumstances, visit A. Go to B.", "ABC")
    assert agrees(reading.goal, parse_formula("F B & G !A"), "ABC")


def test_an_instruction_may_only_forbid():
    (reading,) = read_instruction("Don't go to A, B or C.", "ABC")
    assert forbidden(reading.goal, "ABC") == ("A", "B", "C")


def test_the_explanation_names_the_words_of_each_relation_and_the_ignored_words():
    explained = explain_instruction("Please go to A, then B, and never touch C.", "ABC")
    relations = dict(explained.relations)
    assert relations["visit A"] == "go to A" and relations["A before B"] == "then"
    assert relations["never C"] == "never touch C"  # the words that made it, fillers left out
    assert "Please" in explained.ignored and not {"A", "B", "C"} & set(explained.ignored)
    words = [w for _, text in explained.relations for w in text.split()]
    assert set(words) | set(explained.ignored) >= {"Please", "go", "to", "then", "never", "touch"}


def test_judging_counts_visit_sequences_and_finds_polarity_errors():
    assert len(visit_sequences(("A", "B", "C", "D"))) == 1 + 4 + 12 + 36 + 108  # no object twice in a row
    f, g = parse_formula("F(A & F B)"), parse_formula("F(B & F A)")
    assert agrees(f, f, "AB") and not agrees(f, g, "AB")
    avoid = parse_formula("F A & G !C")
    assert forbidden(avoid, "ABC") == ("C",)
    assert polarity_errors(parse_formula("F A"), avoid, "ABC") == ("C",)
    assert polarity_errors(parse_formula("F A & G !C & G !B"), avoid, "ABC") == ()  # stricter is not a polarity error


def test_readings_are_deterministic_and_weights_sum_to_one_on_every_corpus():
    for name in ("blind_dev.jsonl", "review_cases.jsonl", "reader_cases.jsonl"):
        for item in corpus(name):
            a = read_instruction(item["instruction"], tuple(item["objects"]))
            b = read_instruction(item["instruction"], tuple(item["objects"]))
            assert [(str(r.goal), r.weight) for r in a] == [(str(r.goal), r.weight) for r in b]
            assert abs(sum(r.weight for r in a) - 1) < 1e-12 and len({r.goal for r in a}) == len(a)


def test_every_phrasing_pair_of_the_grammar_keeps_its_objects():
    # the letters the reader reports are exactly those the text names, for sentences built from the lexicon's pieces
    pieces = ["go to {x}", "never touch {x}", "{x} or {y}", "{x} and {y} in any order", "{x} first", "after {x}"]
    for a, b in itertools.product(pieces, repeat=2):
        text = a.format(x="A", y="B") + ", then " + b.format(x="C", y="A") + "."
        try:
            readings = read_instruction(text, "ABC")
        except InstructionError as e:
            assert str(e)
            continue
        named = {o for o in re.findall(r"\b[A-Z]\b", text)}
        assert {o for r in readings for o in atoms(r.goal)} <= named


GLTL_FORMAT = [  # our own sentences, in GLTL's token format (no GLTL text may enter the repository)
    (
        "kindly roll over to the orange zone and afterwards the violet zone",
        "finally ( red_room and finally blue_room )",
    ),
    ("please head over to brown", "( finally ( green_room ) and globally ( negation yellow_room ) )"),
    ("frobnicate the lime region", "finally green_room"),
    (
        "swing by the navy spot but don t swing by the pink spot",
        "( finally ( blue_room ) and globally ( negation red_room ) )",
    ),
    ("fetch the chair", "finally ( red_room and finally x_room )"),
]


def test_the_gltl_script_reads_a_file_given_by_path_and_prints_its_figures(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "tiny.jsonl"
    path.write_text(
        "".join(
            json.dumps({"id": k, "sentence": s.split(), "ltl": l.split()}) + "\n"
            for k, (s, l) in enumerate(GLTL_FORMAT)
        )
    )
    script = Path(__file__).parent.parent / "experiments" / "gltl_eval.py"
    r = subprocess.run(
        [sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["instructions"], out["skipped"]) == (4, 1)  # the x_room task is skipped
    assert out["accuracy"] == 0.5 and out["polarity_errors"] == 1 and out["refusals"] == 1
    assert out["by_kind"]["avoid"] == {
        "instructions": 2, "accuracy": 0.5, "intended_among_readings": 0.5, "polarity_errors": 1, "refusals": 0
    }  # fmt: skip
    missing = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "none.jsonl")], capture_output=True, text=True, check=False
    )
    assert missing.returncode != 0 and "not a file" in missing.stderr


def test_the_script_measures_a_corpus_in_the_blind_format_too(tmp_path):
    import subprocess
    import sys

    items = corpus("review_cases.jsonl")[:3] + [
        {"id": "x1", "instruction": "Go to A.", "objects": ["A", "B", "C"], "intended": "F A & G !C", "family": "f"},
        {"id": "x2", "instruction": "Zorp A.", "objects": ["A", "B", "C"], "intended": "F A", "family": "f"},
    ]
    path = tmp_path / "corpus.jsonl"
    path.write_text("".join(json.dumps(i) + "\n" for i in items))
    script = Path(__file__).parent.parent / "experiments" / "gltl_eval.py"
    r = subprocess.run(
        [sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["instructions"], out["accuracy"], out["polarity_errors"], out["refusals"]) == (5, 0.6, 1, 1)
    assert out["by_family"]["f"] == {"instructions": 2, "accuracy": 0.0}


def test_the_gltl_rules_turn_colours_into_objects_and_join_contractions():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "gltl_eval", Path(__file__).parent.parent / "experiments" / "gltl_eval.py"
    )
    gltl = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gltl)
    text = gltl.instruction("swing by the large navy spot but don t swing by the pink one".split())  # noqa: SIM905
    assert text == "Swing by B spot but don't swing by A."
    goal, kind = gltl.label("( finally ( blue_room ) and globally ( negation red_room ) )".split())  # noqa: SIM905
    assert kind == "avoid" and agrees(goal, parse_formula("F B & G !A"), "ABCD")


@pytest.mark.parametrize(
    "text",
    ["Never visit these: A and B. Go to C.", "Avoid the following: A, B. Go to C.", "Do not visit any of these: A, B. Reach C.",
     "Visit no objects other than C.", "Go to C and nowhere else.", "Go to C, and stay away from the others."],
)  # fmt: skip
def test_a_negation_reaches_the_list_it_points_at(text):
    for r in read_instruction(text, "ABC"):
        assert forbidden(r.goal, "ABC") == ("A", "B"), str(r.goal)


def test_a_negation_no_rule_used_is_refused_not_dropped():
    # the safety net: "it" points at nothing, so "avoid" would have been lost and C read as a visit
    with pytest.raises(InstructionError, match="'Avoid'"):
        read_instruction("Avoid it. C.", "ABC")


def test_no_polarity_error_on_the_whole_blind_corpus():
    """Development and held-out parts alike: a forbidden object is never read as allowed (a refusal is no error)."""
    for name in (
        "blind_dev.jsonl",
        "blind_heldout.jsonl",
        "blind2_dev.jsonl",
        "blind2_heldout.jsonl",
        "blind3_dev.jsonl",
        "blind3_heldout.jsonl",
        "blind4_dev.jsonl",
        "blind4_heldout.jsonl",
        "blind5_dev.jsonl",
        "blind5_heldout.jsonl",
    ):
        for item in corpus(name):
            try:
                top = read_instruction(item["instruction"], tuple(item["objects"]))[0].goal
            except InstructionError:
                continue
            assert polarity_errors(top, parse_formula(item["intended"]), "".join(item["objects"])) == (), item["id"]
