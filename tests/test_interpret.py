import numpy as np
import pytest

from crux_mj.errors import ConfigError, InstructionError
from crux_mj.language.interpret import generate_candidates, parse_instruction
from crux_mj.language.tasks import INSTRUCTION_TEMPLATES, render_instruction
from crux_mj.logic.formulas import visit_order


def test_parser_orders_by_first_occurrence_for_every_template():
    for i in range(len(INSTRUCTION_TEMPLATES)):
        text = render_instruction(("C", "A", "B"), i)
        assert parse_instruction(text, "ABC") == ("C", "A", "B")
    assert parse_instruction("Visit B, then A, then B again, then C.", "ABC") == ("B", "A", "C")


@pytest.mark.parametrize("text", ["", "   ", "Please go somewhere nice.", "Visit D then A."])
def test_parser_rejects_bad_instructions(text):
    with pytest.raises(InstructionError):
        parse_instruction(text, "ABC")


def test_candidates_base_first_distinct_capped_and_complete():
    rng = np.random.default_rng(0)
    base = ("A", "B", "C")
    cands = generate_candidates(base, 8, rng)
    orders = [visit_order(c.goal) for c in cands]
    assert orders[0] == base and cands[0].origin == "base"
    assert orders[1] == ("C", "B", "A")
    assert ("A", "B") in orders and ("A",) in orders
    assert len(set(orders)) == len(orders) == 8  # 6 permutations + 2 truncations
    for k in (1, 2, 5):  # a smaller cap keeps a prefix of the same list
        assert [visit_order(c.goal) for c in generate_candidates(base, k, np.random.default_rng(0))] == orders[:k]
    with pytest.raises(ConfigError):
        generate_candidates(base, 0, rng)


def test_candidates_for_many_objects_are_distinct_permutations():
    base = tuple("ABCDEFGH")
    cands = generate_candidates(base, 20, np.random.default_rng(1))
    assert len(cands) == 20 and len({visit_order(c.goal) for c in cands}) == 20
    assert all(sorted(visit_order(c.goal)) == sorted(base) for c in cands if c.origin == "shuffled")
    assert [c.origin for c in cands[:9]] == ["base", "reverse"] + ["truncated"] * 7


def test_single_label_instruction_has_one_candidate():
    assert [visit_order(c.goal) for c in generate_candidates(("A",), 8, np.random.default_rng(0))] == [("A",)]
