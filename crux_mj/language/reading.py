"""Reading an instruction: a small grammar of visit instructions, and the weighted formulas it may mean.

The grammar (hand-written; any letter case; several sentences; punctuation ``, ; . ! ?``):

* a *visit* verb is optional: visit, go to, reach, stop by, head for, head to, swing by, make
  your way to, get to, move to, touch, and their -ing forms; other words are skipped;
* a *group* of objects: ``A``; ``A and B``; ``both A and B``; ``A, B and C``; ``A or B``;
  ``either A or B``; with ``in any order`` / ``in that order`` / ``or both`` / ``but not both``;
* steps follow each other in the order written, separated by commas, ``then``, ``and then``,
  ``after that``, ``next`` ...; ``first`` / ``start with`` puts a step first, ``finally`` /
  ``lastly`` last; a sentence's steps follow those of the sentence before;
* ``after B`` / ``before B`` behind a step orders B before / after it; in front of one
  (``before C, go to A``, ``having passed A, go to B``, ``once you have visited A, ...``) it
  orders B against the step that follows;
* ``never touch C``, ``avoiding C``, ``without touching C``, ``stay away from C`` forbid C.

Three constructions are ambiguous, and each reading gets the posterior weight of the speaker
model (:func:`crux_mj.language.speaker.construction_weights`): an *and* without ``both`` or an
order (ordered, or in any order); an *or* without ``or both`` / ``but not both`` (inclusive,
or exclusive); and ``after`` / ``before`` behind a step that is not the first / the last (it
attaches to that step, or to the whole sentence). The readings are every combination of
choices, merged where they give the same formula; :func:`read_instruction` returns them
heaviest first.

A reading is an order of *places*; a place holds one node or several visited in any order;
a node is an object or alternatives (``A | B``, one of them only when exclusive). The formula
is the conjunction, over every way of picking one node per place, of the ordered visit of
those nodes, with ``!(F A & F B)`` for each exclusive alternative and ``G !C`` for each
forbidden object.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from ..errors import InstructionError
from ..logic.formulas import Always, And, Eventually, Formula, Not, Or, Prop, conjunction
from .speaker import construction_weights

#: Longest instruction read; longer text is refused with a clear message.
MAX_INSTRUCTION_CHARS = 2000
#: Most ambiguous constructions in one instruction (2**n combinations are read).
MAX_AMBIGUITIES = 8

_KINDS = {
    "VISIT": (
        "visit",
        "visiting",
        "go to",
        "going to",
        "go",
        "reach",
        "reaching",
        "stop by",
        "stopping by",
        "stop at",
        "head for",
        "head to",
        "head over to",
        "heading to",
        "swing by",
        "swinging by",
        "make your way to",
        "get to",
        "getting to",
        "move to",
        "touch",
        "touching",
        "enter",
        "entering",
        "pass by",
        "come to",
    ),
    "SEQ": (
        "then",
        "and then",
        "after that",
        "and after that",
        "afterwards",
        "afterward",
        "next",
        "later",
        "subsequently",
    ),
    "FIRST": ("first", "firstly", "first of all", "start with", "start at", "start by", "begin with", "begin at"),
    "LAST": (
        "finally",
        "and finally",
        "lastly",
        "last",
        "end with",
        "end at",
        "finish with",
        "finish at",
        "at the end",
    ),
    "AFTER": ("after",),
    "BEFORE": ("before",),
    "HAVING": (
        "having passed",
        "having visited",
        "having reached",
        "once you have visited",
        "once you've visited",
        "once you have reached",
        "once you've reached",
        "when you have visited",
        "when you've visited",
    ),
    "NEVER": (
        "never",
        "avoid",
        "avoiding",
        "do not",
        "don't",
        "dont",
        "without",
        "stay away from",
        "keep away from",
        "steer clear of",
    ),
    "BOTH": ("both",),
    "EITHER": ("either",),
    "AND": ("and", "as well as", "plus"),
    "OR": ("or",),
    "ANY_ORDER": ("in any order", "in either order", "in no particular order", "in whatever order"),
    "IN_ORDER": ("in that order", "in this order", "in order"),
    "OR_BOTH": ("or both",),
    "NOT_BOTH": ("but not both", "not both", "and not both"),
}
_PHRASES = {phrase: kind for kind, phrases in _KINDS.items() for phrase in phrases}
_LONGEST = max(len(p.split()) for p in _PHRASES)
_WORD = re.compile(r"[^\W\d_]+(?:'[^\W\d_]+)?|[,;.!?]")


@dataclass(frozen=True)
class Reading:
    """One formula an instruction may mean, with its prior weight (the weights of a reading set sum to 1)."""

    goal: Formula
    weight: float


@dataclass
class _Step:
    """A step as written: its objects, how they combine, and the relations written around it.

    ``combine`` is ``one``, ``and`` or ``or``. ``and_choice`` / ``or_choice`` index the
    ambiguous construction deciding it (None when the words decide: ``ordered`` / ``exclusive``).
    ``relations`` are ``(kind, objects, choice)`` with ``kind`` ``after`` or ``before`` and
    ``choice`` the attachment's ambiguity, None for the nearest step.
    """

    objects: tuple[str, ...]
    combine: str = "one"
    ordered: bool = True
    and_choice: int | None = None
    exclusive: bool = False
    or_choice: int | None = None
    first: bool = False
    last: bool = False
    relations: list[tuple[str, tuple[str, ...], int | None]] = field(default_factory=list)


def read_instruction(instruction: str, labels: Sequence[str]) -> list[Reading]:
    """The formulas ``instruction`` may mean over objects ``labels``, heaviest first, weights summing to 1.

    Raises:
        InstructionError: If the text is empty or too long, names no object or an object not
            in the arena, leaves a word like ``after`` without its object, or asks to visit an
            object it also forbids; the message quotes the offending words.
    """
    if not isinstance(instruction, str) or not instruction.strip():
        raise InstructionError("the instruction is empty; name the objects to visit, e.g. 'Please visit A, then B.'")
    if len(instruction) > MAX_INSTRUCTION_CHARS:
        raise InstructionError(
            f"the instruction has {len(instruction)} characters; at most {MAX_INSTRUCTION_CHARS} are read"
        )
    choices: list[dict[str, float]] = []
    sentences, avoided = _parse(_tokenize(instruction, tuple(labels)), choices)
    visited = {o for steps in sentences for s in steps for o in s.objects + tuple(x for r in s.relations for x in r[1])}
    if not visited:
        raise InstructionError(
            f"the instruction {instruction!r} asks to visit no object; the arena has {', '.join(labels)}"
        )
    both = sorted(visited & set(avoided))
    if both:
        raise InstructionError(f"the instruction is contradictory: it asks to visit {both[0]!r} and never to touch it")
    if len(choices) > MAX_AMBIGUITIES:
        raise InstructionError(
            f"the instruction has {len(choices)} ambiguous phrasings; at most {MAX_AMBIGUITIES} are weighed"
        )
    merged: dict[Formula, float] = {}
    for combo in itertools.product(*(list(c.items()) for c in choices)):
        weight = 1.0
        for _, w in combo:
            weight *= w
        goal = _formula(sentences, [name for name, _ in combo], avoided)
        merged[goal] = merged.get(goal, 0.0) + weight
    total = sum(merged.values())
    return sorted((Reading(g, w / total) for g, w in merged.items()), key=lambda r: -r.weight)


# ---- words to tokens ----------------------------------------------------------------------
def _tokenize(text: str, labels: tuple[str, ...]) -> list[tuple[str, str]]:
    """(kind, word) tokens: objects (``OBJ``), the phrase kinds above, ``COMMA``, ``STOP``; other words are dropped."""
    known = {label.lower(): label for label in labels}
    words = _WORD.findall(text)
    out: list[tuple[str, str]] = []
    i = 0
    while i < len(words):
        word = words[i]
        if word in ",;":
            out.append(("COMMA", word))
        elif word in ".!?":
            out.append(("STOP", word))
        elif len(word) == 1 and (word.lower() in known or ("A" <= word <= "Z" and word != "I")):
            if word.lower() not in known:
                raise InstructionError(
                    f"the instruction names object {word!r}, but the arena has only {', '.join(labels)}"
                )
            out.append(("OBJ", known[word.lower()]))
        else:
            for n in range(min(_LONGEST, len(words) - i), 0, -1):
                phrase = " ".join(w.lower() for w in words[i : i + n])
                if phrase in _PHRASES:
                    out.append((_PHRASES[phrase], phrase))
                    i += n - 1
                    break
        i += 1
    return out


# ---- tokens to steps --------------------------------------------------------------------------
_SEPARATORS = ("COMMA", "SEQ", "FIRST", "LAST")
_MODIFIERS = {"IN_ORDER", "ANY_ORDER", "OR_BOTH", "NOT_BOTH", "VISIT", "AND"}


def _parse(tokens: list[tuple[str, str]], choices: list[dict[str, float]]) -> tuple[list[list[_Step]], list[str]]:
    """The steps of each sentence in written order, and the forbidden objects."""
    sentences, avoided = [], []
    for sentence in _split(tokens, "STOP"):
        pieces: list[tuple[str, list[tuple[str, str]]]] = []  # (the separator in front, tokens)
        lead, piece = "", []
        for kind, word in sentence + [("COMMA", "")]:
            if kind not in _SEPARATORS:
                piece.append((kind, word))
                continue
            if piece and pieces and not any(k == "OBJ" for k, _ in piece) and {k for k, _ in piece} <= _MODIFIERS:
                pieces[-1][1].extend(piece)  # ", or both", ", in that order": they qualify the piece before
            elif piece:
                pieces.append((lead, piece))
            if piece:
                lead = ""
            if kind in ("FIRST", "LAST") or (kind == "SEQ" and not lead):
                lead = kind
            piece = []
        steps: list[_Step] = []
        pending: list[tuple[str, tuple[str, ...]]] = []  # relations in front of the next step
        for lead, piece in pieces:
            step = _piece(piece, lead, pending, avoided)
            if step is not None:
                steps.append(step)
        if pending:
            raise InstructionError(f"'{pending[-1][0]} {' '.join(pending[-1][1])}' is not followed by a step")
        for k, step in enumerate(steps):  # the ambiguities, in order of appearance
            if step.combine == "or" and step.or_choice == -1:
                step.or_choice = _ambiguity(choices, "or")
            if step.combine == "and" and step.and_choice == -1:
                step.and_choice = _ambiguity(choices, "and")
            for i, (kind, objects, choice) in enumerate(step.relations):
                inner = (kind == "after" and k > 0) or (kind == "before" and k < len(steps) - 1)
                if choice == -1:  # written behind the step: the nearest step, or the whole sentence?
                    step.relations[i] = (kind, objects, _ambiguity(choices, "after") if inner else None)
        if steps:
            sentences.append(steps)
    return sentences, avoided


def _split(tokens: list[tuple[str, str]], kind: str) -> list[list[tuple[str, str]]]:
    out, current = [], []
    for tok in tokens:
        if tok[0] == kind:
            out.append(current)
            current = []
        else:
            current.append(tok)
    return [part for part in out + [current] if part]


def _piece(piece, lead, pending, avoided) -> _Step | None:
    """One piece between separators: a prohibition, a relation in front of the next step, or a step.

    Ambiguities the words do not settle are marked -1 here and numbered by :func:`_parse`.
    """
    if piece[0][0] == "AND":  # "..., and never touch C": here the conjunction joins clauses
        piece = piece[1:]
    kinds = [k for k, _ in piece]
    objects = tuple(w for k, w in piece if k == "OBJ")
    text = " ".join(w for _, w in piece)
    if not kinds or set(kinds) <= _MODIFIERS:
        return None
    if kinds[0] == "NEVER":
        if not objects:
            raise InstructionError(f"'{text}' names no object to avoid")
        avoided.extend(objects)
        return None
    if kinds[0] in ("AFTER", "BEFORE", "HAVING"):
        if not objects:
            raise InstructionError(f"'{text}' names no object")
        pending.append(("before" if kinds[0] == "BEFORE" else "after", objects))
        return None
    cut = next((i for i, k in enumerate(kinds) if k in ("AFTER", "BEFORE", "NEVER")), len(kinds))
    head = set(kinds[:cut])
    group = tuple(w for k, w in piece[:cut] if k == "OBJ")
    if not group:
        raise InstructionError(f"'{text}' names no object to visit")
    step = _Step(group, first=lead == "FIRST", last=lead == "LAST")
    if len(group) > 1 and "OR" in head:
        step.combine = "or"
        if "OR_BOTH" in head or "NOT_BOTH" in head:
            step.exclusive = "NOT_BOTH" in head
        else:
            step.or_choice = -1
    elif len(group) > 1:
        step.combine = "and"
        if "BOTH" in head or "ANY_ORDER" in head:
            step.ordered = False
        elif "IN_ORDER" not in head:
            step.and_choice = -1
    step.relations = [(kind, objs, None) for kind, objs in pending]  # in front: the step that follows
    pending.clear()
    rest = piece[cut:]
    while rest:
        j = next((i for i in range(1, len(rest)) if rest[i][0] in ("AFTER", "BEFORE", "NEVER")), len(rest))
        objs = tuple(w for k, w in rest[:j] if k == "OBJ")
        if not objs:
            raise InstructionError(f"'{rest[0][1]}' is not followed by an object")
        if rest[0][0] == "NEVER":
            avoided.extend(objs)
        else:
            step.relations.append((rest[0][0].lower(), objs, -1))
        rest = rest[j:]
    return step


def _ambiguity(choices: list[dict[str, float]], construction: str) -> int:
    choices.append(construction_weights()[construction])
    return len(choices) - 1


# ---- steps to a formula ---------------------------------------------------------------------------
def _formula(sentences: list[list[_Step]], combo: list[str], avoided: list[str]) -> Formula:
    """The formula of one combination of choices (module docstring)."""
    groups: list[list[list[tuple[tuple[str, ...], bool]]]] = [[], [], []]  # first, unmarked, last
    for steps in sentences:
        for group, unit in _units(steps, combo):
            groups[group] += _unit_places(unit, combo)
    places = groups[0] + groups[1] + groups[2]
    chains = [_ordered(chain) for chain in itertools.product(*places)]
    exclusive = [
        Not(And(Eventually(Prop(a)), Eventually(Prop(b))))
        for place in places
        for objs, ex in place
        if ex
        for a, b in itertools.combinations(objs, 2)
    ]
    forbidden = [Always(Not(Prop(o))) for o in dict.fromkeys(avoided)]
    return conjunction(list(dict.fromkeys(chains + exclusive + forbidden)))


def _units(steps: list[_Step], combo: list[str]) -> list[tuple[int, _Step]]:
    """A sentence's steps in order, each with its group (0 first, 1 unmarked, 2 last): the steps marked first
    and last go to the front and the back of the whole instruction, and the relations become steps of
    their own, in the group of the step they are placed against."""
    group = [0 if s.first else 2 if s.last else 1 for s in steps]
    units = [(g, s) for g in range(3) for s, gs in zip(steps, group) if gs == g]
    for _, step in list(units):
        for kind, objects, choice in step.relations:
            whole = choice is not None and combo[choice] == "whole"  # None: the nearest step
            new = _Step(objects, combine="and" if len(objects) > 1 else "one", ordered=True)
            at = next(i for i, (_, s) in enumerate(units) if s is step)
            if kind == "after":
                where = 0 if whole else at
            else:
                where = len(units) if whole else at + 1
            anchor = units[0 if whole else at] if kind == "after" else units[-1 if whole else at]
            units.insert(where, (anchor[0], new))
    return units


def _unit_places(unit: _Step, combo: list[str]) -> list[list[tuple[tuple[str, ...], bool]]]:
    """A unit's places: an *or* one place of alternatives, an unordered *and* one place, else one per object."""
    if unit.combine == "or":
        exclusive = unit.exclusive if unit.or_choice is None else combo[unit.or_choice] == "exclusive"
        return [[(unit.objects, exclusive)]]
    if unit.combine == "and" and not (unit.ordered if unit.and_choice is None else combo[unit.and_choice] == "ordered"):
        return [[((o,), False) for o in unit.objects]]
    return [[((o,), False)] for o in unit.objects]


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
