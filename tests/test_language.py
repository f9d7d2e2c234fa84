"""The new language: the reading grammar, the speaker model's posterior, and CRUX scoring by belief."""

import itertools
import time
from collections import defaultdict

import numpy as np
import pytest
from conftest import draws
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crux_mj.agents.decision import decide_crux
from crux_mj.config import AgentConfig, ArenaConfig, NoiseConfig, TaskConfig
from crux_mj.errors import InstructionError
from crux_mj.language.reading import MAX_AMBIGUITIES, read_instruction
from crux_mj.language.speaker import INTENTS, PHRASINGS, Intent, construction_weights, every_phrasing, phrase
from crux_mj.language.tasks import Task, sample_spoken_task, sample_task
from crux_mj.logic.automata import compile_task, implies
from crux_mj.logic.formulas import And, parse_formula
from crux_mj.world.grid import Cell
from crux_mj.world.physics import Physics

LABELS = ("A", "B", "C")
# objects at distinct, far-apart cells of the 6x6 grid, so that tasks differ on this layout as formulas do
LAYOUT = (("A", Cell(0, 5)), ("B", Cell(5, 0)), ("C", Cell(5, 5)))


def same_task(f, g, layout=LAYOUT, grid=6):
    a, b = compile_task(f, layout, grid), compile_task(g, layout, grid)
    return implies(a, b) and implies(b, a)


def test_every_phrasing_of_the_speaker_is_read_with_its_intent_among_the_readings():
    pairs = every_phrasing(LABELS)
    assert len(pairs) == sum(len(PHRASINGS[k]) for k in INTENTS) * 6
    for intent, text in pairs:
        readings = read_instruction(text, LABELS)
        assert abs(sum(r.weight for r in readings) - 1.0) < 1e-12
        assert [r.weight for r in readings] == sorted((r.weight for r in readings), reverse=True)
        assert any(same_task(r.goal, intent.goal) for r in readings), (text, [str(r.goal) for r in readings])


def test_the_weights_are_the_exact_posterior_of_the_speaker_model():
    # P(words, intent) by enumeration: a kind uniformly, roles by a uniform permutation, a phrasing
    # with its probability, and for the symmetric kinds x and y swapped half the time
    joint = defaultdict(list)
    for kind in INTENTS:
        for x, y, z in itertools.permutations(LABELS):
            for template, p, _ in PHRASINGS[kind]:
                swaps = ((x, y), (y, x)) if kind in ("pair_then", "or_then", "xor_then") else ((x, y),)
                for sx, sy in swaps:
                    words = template.format(x=sx, y=sy, z=z)
                    joint[words].append((Intent(kind, x, y, z).goal, p / len(INTENTS) / 6 / len(swaps)))
    ambiguous = 0
    for words, options in joint.items():
        total = sum(p for _, p in options)
        readings = read_instruction(words, LABELS)
        for r in readings:
            posterior = sum(p for g, p in options if same_task(g, r.goal)) / total
            assert abs(posterior - r.weight) < 1e-12, (words, str(r.goal), posterior, r.weight)
        ambiguous += len(readings) > 1
    assert ambiguous == 3 * 6  # the and, or and after phrasings, over every assignment of roles


@pytest.mark.parametrize(
    "text,expected",
    [
        ("Visit A.", {"F A": 1.0}),
        ("go to b then a", {"F(B & F A)": 1.0}),
        ("Reach A and then B and then C.", {"F(A & F(B & F C))": 1.0}),
        ("Visit A, B, C, in that order.", {"F(A & F(B & F C))": 1.0}),
        ("Both A and B.", {"F A & F B": 1.0}),
        ("A and B in any order, then C.", {"F(A & F C) & F(B & F C)": 1.0}),
        ("Either A or B, or both, then C.", {"F((A | B) & F C)": 1.0}),
        ("Either A or B but not both.", {"F(A | B) & !(F A & F B)": 1.0}),
        ("Finally C. First A.", {"F(A & F C)": 1.0}),
        ("Start with B, then A, and finally C.", {"F(B & F(A & F C))": 1.0}),
        ("Visit A after B.", {"F(B & F A)": 1.0}),
        ("Visit A before B.", {"F(A & F B)": 1.0}),
        ("Before C, go to A.", {"F(A & F C)": 1.0}),
        ("Having passed A, go to B.", {"F(A & F B)": 1.0}),
        ("Once you've visited B, head to C.", {"F(B & F C)": 1.0}),
        ("Visit A. Then B.", {"F(A & F B)": 1.0}),
        ("Visit A, then B, and never touch C.", {"F(A & F B) & G !C": 1.0}),
        ("Go to A without touching C.", {"F A & G !C": 1.0}),
        ("Stay away from B; reach C.", {"F C & G !B": 1.0}),
        ("A and B, then C.", {"F(A & F C) & F(B & F C)": 10 / 13, "F(A & F(B & F C))": 3 / 13}),
        ("A or B, then C.", {"F((A | B) & F C)": 0.6, "F((A | B) & F C) & !(F A & F B)": 0.4}),
        ("Go to A, then C after B.", {"F(A & F(B & F C))": 0.6, "F(B & F(A & F C))": 0.4}),
    ],
)
def test_each_construction_of_the_grammar_reads_as_documented(text, expected):
    readings = read_instruction(text, LABELS)
    assert len(readings) == len(expected), [str(r.goal) for r in readings]
    for (formula, weight), r in zip(sorted(expected.items(), key=lambda kv: -kv[1]), readings):
        assert same_task(r.goal, parse_formula(formula)), (text, str(r.goal), formula)
        assert abs(r.weight - weight) < 1e-12


def test_the_posterior_of_each_construction_sums_to_one_and_leans_as_the_phrasings_do():
    w = construction_weights()
    for options in w.values():
        assert abs(sum(options.values()) - 1.0) < 1e-12
    assert w["and"]["any order"] > w["and"]["ordered"] and w["or"]["inclusive"] > w["or"]["exclusive"]
    assert w["after"]["nearest"] > w["after"]["whole"]


@pytest.mark.parametrize(
    "text,words",
    [
        ("", "empty"),
        ("Please go somewhere nice.", "no object"),
        ("Visit D then A.", "'D'"),
        ("Visit A, then avoid A.", "'A'"),
        ("Visit A after.", "after"),
        ("Visit " + "A, " * 1500, "characters"),
    ],
)
def test_bad_instructions_are_refused_with_words_a_user_can_act_on(text, words):
    with pytest.raises(InstructionError, match=words):
        read_instruction(text, LABELS)


def test_too_many_ambiguities_are_refused():
    text = " ".join(f"{a} and {b}, then C." for a, b in [("A", "B")] * (MAX_AMBIGUITIES + 1))
    with pytest.raises(InstructionError, match="ambiguous"):
        read_instruction(text, LABELS)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.one_of(
            st.sampled_from(
                ["A", "B", "C", "and", "or", "then", "after", "before", "both", "either", "never", ",", "."]
            ),
            st.sampled_from(["in any order", "or both", "but not both", "first", "finally", "having passed"]),
            st.text(max_size=12),
        ),
        max_size=40,
    )
)
def test_any_text_is_read_or_refused_cleanly_and_quickly(parts):
    text = " ".join(parts)
    t0 = time.perf_counter()
    try:
        readings = read_instruction(text, LABELS)
    except InstructionError as e:
        assert str(e) and "\n" not in str(e)
    else:
        assert readings and abs(sum(r.weight for r in readings) - 1.0) < 1e-9
        assert len({r.goal for r in readings}) == len(readings)
    assert time.perf_counter() - t0 < 2.0  # generous: a grammar, not a search


def test_spoken_tasks_say_what_their_intent_means():
    arena = ArenaConfig()
    for seed in range(40):
        task, intent = sample_spoken_task(arena, TaskConfig(), np.random.default_rng(seed))
        assert task.true_goal == intent.goal
        assert any(
            same_task(r.goal, task.true_goal, task.objects) for r in read_instruction(task.instruction, task.labels)
        )
    assert phrase(intent, np.random.default_rng(0)) == phrase(intent, np.random.default_rng(0))


def test_belief_with_one_certain_reading_is_the_oracle_on_the_same_draws(engine):
    arena, cfg = ArenaConfig(), AgentConfig(rollouts=60)
    for seed in range(3):
        task = sample_task(arena, TaskConfig(), np.random.default_rng(seed))  # the paper's templates: one reading
        assert len(read_instruction(task.instruction, task.labels)) == 1
        noise = NoiseConfig(0.3, 1)
        decided = [
            decide_crux(
                Physics(arena, task), engine, noise, cfg, np.random.default_rng(seed), draws(seed, 60), 30, scoring=s
            )
            for s in ("belief", "oracle")
        ]
        belief, oracle = decided
        assert [str(s.candidate.goal) for s in belief.scores] == [str(s.candidate.goal) for s in oracle.scores]
        assert [s.estimate for s in belief.scores] == [s.estimate for s in oracle.scores]
        assert belief.chosen_index == oracle.chosen_index


def test_when_the_order_is_unclear_crux_hedges_and_the_hedge_meets_either_reading(engine):
    # "Go to A, then C after B": A, B, C (weight 0.6) or B, A, C (0.4); with no noise each reading's
    # plan meets only itself (on this layout neither passes the other's order on its way), so by belief
    # it scores its weight, while a hedge (A, B, A, C or B, A, B, C) meets both
    arena, layout = ArenaConfig(), LAYOUT
    truth = parse_formula("F(B & F(A & F C))")  # the lighter reading: the oracle would pick it
    task = Task(6, layout, Cell(0, 0), "Go to A, then C after B.", truth)
    cfg = AgentConfig(rollouts=20)
    decision = decide_crux(
        Physics(arena, task), engine, NoiseConfig(0.0, 0), cfg, np.random.default_rng(0), draws(0, 20, 40), 40
    )
    chosen = decision.chosen
    assert chosen.candidate.origin == "hedge" and chosen.estimate == 1.0
    readings = [r.goal for r in decision.readings]
    assert chosen.candidate.goal == And(readings[0], readings[1])
    by_goal = {s.candidate.goal: s.estimate for s in decision.scores}
    assert by_goal[readings[0]] == pytest.approx(0.6) and by_goal[readings[1]] == pytest.approx(0.4)
    oracle = decide_crux(
        Physics(arena, task),
        engine,
        NoiseConfig(0.0, 0),
        cfg,
        np.random.default_rng(0),
        draws(0, 20, 40),
        40,
        scoring="oracle",
    )
    # the oracle knows the truth and needs no hedge: it keeps the paper's candidates and meets the truth
    assert oracle.readings == () and {s.candidate.origin for s in oracle.scores}.isdisjoint({"reading", "hedge"})
    assert oracle.chosen.estimate == 1.0 and oracle.chosen.plan.length < chosen.plan.length
