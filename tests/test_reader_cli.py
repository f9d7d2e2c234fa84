"""crux-mj interpret --explain: the words behind each relation, the ignored words, and refusals that name a word."""

import json

import pytest

LAYOUT = ["--layout", "A=0,5 B=5,0 C=5,5"]


@pytest.fixture
def run(cli):
    """``crux-mj interpret ARGS --layout ...`` in this process."""
    return lambda *args: cli("interpret", *args, *LAYOUT)


def test_explain_shows_which_words_made_which_relation_and_what_was_ignored(run):
    r = run("Kindly go to C only once you have visited A, and never touch B.", "--explain")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("1.000") and "!C U A" in lines[0] and "G !B" in lines[0]
    explained = {line.split("<-")[0].strip(): line.split("<-")[1].strip() for line in lines[1:] if "<-" in line}
    assert explained["A before C"] == "'only once visited A'" and explained["never B"] == "'never touch B'"
    assert explained["not C until A"] == "'only once visited A'"
    assert lines[-1].startswith("  ignored:") and "'Kindly'" in lines[-1] and "'B'" not in lines[-1]


def test_explain_with_json_adds_the_explanation_and_keeps_the_rest(run):
    plain = json.loads(run("Go to A, then B.", "--json").stdout)
    r = run("Go to A, then B.", "--json", "--explain")
    out = json.loads(r.stdout)
    assert set(out) == set(plain) | {"explanation"} and out["candidates"] == plain["candidates"]
    assert ["A before B", "then"] in out["explanation"]["relations"]


def test_a_word_the_reader_does_not_know_next_to_an_object_exits_2_naming_it(run):
    r = run("Frobnicate B and go to C.", "--explain")
    assert r.returncode == 2 and r.stdout == ""
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("crux-mj: error:") and "'Frobnicate'" in line and "B" in line
