"""Reading an instruction: the weighted formulas it may mean, and which words said what.

The words become relations (:mod:`crux_mj.language.relations`: visits, the order between them,
avoidances, until-constraints), and the relations compose into an LTLf task:

* the steps, in written order, with those marked *first* at the front and *last* at the back of
  the whole instruction; a relation's new target goes next to its anchor; a relation between two
  steps orders them, moving a step as little as the orders allow (the closest order, counted in
  swapped pairs, that meets every relation);
* that order is a chain of *places*; a place holds one node or several visited in any order; a
  node is an object or alternatives (``A | B``, one of them only when exclusive). The formula is
  the conjunction, over every way of picking one node per place, of the ordered visit of those
  nodes, with ``!(F A & F B)`` for each exclusive alternative, ``!X U Y`` for "not X until Y",
  ``!F(Y & F X)`` for "not X after Y", ``G !X`` for each forbidden object, and the alternatives
  of a clause-level "or".

Three constructions are ambiguous, and each reading gets the posterior weight of the speaker
model (:func:`crux_mj.language.speaker.construction_weights`): an *and* without ``both`` or an
order (ordered, or in any order); an *or* without ``or both`` / ``but not both`` (inclusive,
or exclusive); and ``after`` / ``before`` behind a step that is not the first / the last of its
sentence (it attaches to that step, or to the whole sentence). The readings are every
combination of choices, merged where they give the same formula; :func:`read_instruction`
returns them heaviest first.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import InstructionError
from ..logic.formulas import Always, And, Eventually, Formula, Not, Or, Prop, Until, conjunction
from .relations import Node, Structure, relate

#: Longest instruction read; longer text is refused with a clear message.
MAX_INSTRUCTION_CHARS = 2000
#: Most ambiguous constructions in one instruction (2**n combinations are read).
MAX_AMBIGUITIES = 8
#: Most steps whose order is searched exactly when relations move one; beyond, a greedy order.
_EXACT_ORDER_STEPS = 14


@dataclass(frozen=True)
class Reading:
    """One formula an instruction may mean, with its prior weight (the weights of a reading set sum to 1)."""

    goal: Formula
    weight: float


@dataclass(frozen=True)
class Explanation:
    """Which words of an instruction made which relation, and which words said nothing.

    Attributes:
        relations: ``(relation, words)`` pairs, e.g. ``("A before B", "visit B after A")``, in written order.
        ignored: The words the reader skipped (fillers, and words it does not know away from any object).
    """

    relations: tuple[tuple[str, str], ...]
    ignored: tuple[str, ...]


def read_instruction(instruction: str, labels: Sequence[str]) -> list[Reading]:
    """The formulas ``instruction`` may mean over objects ``labels``, heaviest first, weights summing to 1.

    Raises:
        InstructionError: If the text is empty or too long, names no object or an object not in the
            arena, puts a word the reader does not know next to an object, leaves a word like ``after``
            without its object, orders steps in a circle, or asks to visit an object it also forbids;
            the message quotes the offending words.
    """
    structure = _structure(instruction, labels)
    if len(structure.choices) > MAX_AMBIGUITIES:
        raise InstructionError(
            f"the instruction has {len(structure.choices)} ambiguous phrasings; at most {MAX_AMBIGUITIES} are weighed"
        )
    merged: dict[Formula, float] = {}
    for combo in itertools.product(*(list(c.items()) for c in structure.choices)):
        weight = 1.0
        for _, w in combo:
            weight *= w
        goal = _formula(structure, [name for name, _ in combo])
        merged[goal] = merged.get(goal, 0.0) + weight
    total = sum(merged.values())
    return sorted((Reading(g, w / total) for g, w in merged.items()), key=lambda r: -r.weight)


def explain_instruction(instruction: str, labels: Sequence[str]) -> Explanation:
    """Which words of ``instruction`` made which relation, and which were ignored (for ``interpret --explain``).

    Raises:
        InstructionError: As :func:`read_instruction`.
    """
    structure = _structure(instruction, labels)
    return Explanation(tuple(structure.explanation), tuple(structure.ignored))


def _structure(instruction: str, labels: Sequence[str]) -> Structure:
    if not isinstance(instruction, str) or not instruction.strip():
        raise InstructionError("the instruction is empty; name the objects to visit, e.g. 'Please visit A, then B.'")
    if len(instruction) > MAX_INSTRUCTION_CHARS:
        raise InstructionError(
            f"the instruction has {len(instruction)} characters; at most {MAX_INSTRUCTION_CHARS} are read"
        )
    structure = relate(instruction, labels)
    if not (any(structure.sentences) or structure.alternatives or structure.avoided or structure.untils):
        raise InstructionError(
            f"the instruction {instruction!r} asks to visit no object; the arena has {', '.join(labels)}"
        )
    return structure


# ---- relations to a chain of places ----------------------------------------------------------------------
def _chain(structure: Structure, combo: list[str]) -> list[Node]:
    """The steps in order: first / unmarked / last, relations' new targets next to their anchors, then the
    closest order that meets every relation (module docstring)."""
    sentences = [[(0 if n.first else 2 if n.last else 1, n) for g in range(3) for n in s if (0 if n.first else 2 if n.last else 1) == g] for s in structure.sentences]  # fmt: skip
    edges: list[tuple[Node, Node]] = []
    previous: Node | None = None
    for steps in structure.sentences:  # "B, then C": a sequence word is an order, not only the order written
        for a, b in zip([previous] + steps, steps):
            if a is not None and b.seq:
                edges.append((a, b))
        previous = steps[-1] if steps else previous
    for r in structure.relations:
        edges.append((r.target, r.anchor) if r.kind == "after" else (r.anchor, r.target))
        if not r.new:
            continue
        units = next((u for u in sentences if any(n is r.anchor for _, n in u)), None)
        if units is None:  # the anchor is no step (a part of a group in any order): a place of its own
            sentences.append([(1, r.target)])
            continue
        whole = r.choice is not None and combo[r.choice] == "whole"
        at = next(i for i, (_, n) in enumerate(units) if n is r.anchor)
        if r.kind == "after":
            where, anchor = (0 if whole else at), units[0 if whole else at]
        else:
            where, anchor = (len(units) if whole else at + 1), units[-1 if whole else at]
        units.insert(where, (anchor[0], r.target))
    order = [n for g in range(3) for units in sentences for gn, n in units if gn == g]
    return _closest_order(order, edges)


def _closest_order(order: list[Node], edges: list[tuple[Node, Node]]) -> list[Node]:
    """``order`` if it meets every edge (a before b); else the order that does with the fewest pairs swapped."""
    index = {id(n): i for i, n in enumerate(order)}
    pairs = {(index[id(a)], index[id(b)]) for a, b in edges if id(a) in index and id(b) in index and a is not b}
    if all(i < j for i, j in pairs):
        return order
    n = len(order)
    preds = [0] * n
    for i, j in pairs:
        preds[j] |= 1 << i
    if n > _EXACT_ORDER_STEPS:  # greedy: the earliest step whose predecessors are all placed
        placed, out = 0, []
        while len(out) < n:
            nxt = next((x for x in range(n) if not placed >> x & 1 and preds[x] & ~placed == 0), None)
            if nxt is None:
                raise InstructionError(_circle_message(order, pairs))
            placed |= 1 << nxt
            out.append(order[nxt])
        return out
    full = (1 << n) - 1
    best: dict[int, float] = {full: 0}

    def cost(mask: int) -> float:
        # the fewest swapped pairs to place the steps not in mask, after those in mask
        if mask in best:
            return best[mask]
        value = float("inf")
        for x in range(n):
            if mask >> x & 1 or preds[x] & ~mask:
                continue
            later_before = sum(1 for y in range(x) if not mask >> y & 1)  # steps written before x placed after it
            value = min(value, later_before + cost(mask | 1 << x))
        best[mask] = value
        return value

    if cost(0) == float("inf"):
        raise InstructionError(_circle_message(order, pairs))
    mask, out = 0, []
    while mask != full:
        for x in range(n):
            if mask >> x & 1 or preds[x] & ~mask:
                continue
            if sum(1 for y in range(x) if not mask >> y & 1) + cost(mask | 1 << x) == cost(mask):
                out.append(order[x])
                mask |= 1 << x
                break
    return out


def _circle_message(order: list[Node], pairs: set[tuple[int, int]]) -> str:
    """The refusal for orders that cannot all hold, naming two steps of the circle (a pair ordered both ways, if any)."""
    i, j = next(((i, j) for i, j in sorted(pairs) if (j, i) in pairs), min(pairs))
    a, b = ("/".join(order[i].objects) or "a step"), ("/".join(order[j].objects) or "a step")
    return f"the instruction's orders cannot all hold: they put {a} and {b} in a circle; say the order once"


def _places(node: Node, combo: list[str]) -> list[list[tuple[tuple[str, ...], bool]]]:
    """A node's places: an *or* one place of alternatives, an unordered *and* or a ``par`` one place, else one per object."""
    if node.combine == "par":
        return [[entry for part in node.parts for place in _places(part, combo) for entry in place]]
    if node.combine == "or":
        exclusive = node.exclusive if node.or_choice is None else combo[node.or_choice] == "exclusive"
        return [[(node.objects, bool(exclusive))]]
    if node.combine == "and" and not (node.ordered if node.and_choice is None else combo[node.and_choice] == "ordered"):
        return [[((o,), False) for o in node.objects]]
    return [[((o,), False)] for o in node.objects]


# ---- places to a formula ---------------------------------------------------------------------------------
def _formula(structure: Structure, combo: list[str]) -> Formula:
    """The formula of one combination of choices (module docstring)."""
    places = [p for n in _chain(structure, combo) for p in _places(n, combo)]
    chains, exclusive = _visits(places)
    alternatives = []
    for branches in structure.alternatives:
        options = []
        for branch in branches:
            branch_chains, branch_exclusive = _visits([p for n in branch for p in _places(n, combo)])
            options.append(conjunction(branch_chains + branch_exclusive))
        alternative = options[0]
        for option in options[1:]:
            alternative = Or(alternative, option)
        alternatives.append(alternative)
    untils = [Until(Not(Prop(x)), _node_formula(n)) for x, n in structure.untils for _ in [0] if n.combine != "and"]
    untils += [Until(Not(Prop(x)), Prop(o)) for x, n in structure.untils if n.combine == "and" for o in n.objects]
    not_after = [Not(Eventually(And(_node_formula(n), Eventually(Prop(x))))) for x, n in structure.not_after]
    forbidden = [Always(Not(Prop(o))) for o in dict.fromkeys(structure.avoided)]
    free = [Eventually(_node_formula(n)) for n in structure.free]
    return conjunction(list(dict.fromkeys(chains + exclusive + alternatives + free + untils + not_after + forbidden)))


def _visits(places: list[list[tuple[tuple[str, ...], bool]]]) -> tuple[list[Formula], list[Formula]]:
    """The ordered visits of a chain of places, and the exclusions of its exclusive alternatives."""
    chains = [_ordered(chain) for chain in itertools.product(*places)] if places else []
    exclusive = [
        Not(And(Eventually(Prop(a)), Eventually(Prop(b))))
        for place in places
        for objs, ex in place
        if ex
        for a, b in itertools.combinations(objs, 2)
    ]
    return chains, exclusive


def _node_formula(node: Node) -> Formula:
    """A node as a state formula: the object, or its alternatives (``A | B``)."""
    objects = node.objects or tuple(o for p in node.parts for o in p.objects)
    out: Formula = Prop(objects[0])
    for o in objects[1:]:
        out = Or(out, Prop(o))
    return out


def _ordered(chain: Sequence[tuple[tuple[str, ...], bool]]) -> Formula:
    """The ordered visit of a chain of nodes, a node being one object or alternatives."""

    def node(objects: tuple[str, ...]) -> Formula:
        out: Formula = Prop(objects[0])
        for o in objects[1:]:
            out = Or(out, Prop(o))
        return out

    formula: Formula = Eventually(node(chain[-1][0]))
    for objects, _ in reversed(chain[:-1]):
        formula = Eventually(And(node(objects), formula))
    return formula
