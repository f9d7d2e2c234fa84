"""How phrases relate: visits, the order between them, and what is forbidden (the reader's few rules).

What each phrase says is read by :mod:`crux_mj.language.meaning` (rule 1 below); this module
relates the phrases (rules 2 to 6):

1. **Polarity** (:mod:`crux_mj.language.meaning`): an odd count of negations forbids the group,
   an even one visits it; "if you like" makes it optional.
2. **Relations.** ``after`` / ``before`` / ``until`` (and their synonyms: once, having, prior to,
   ahead of, later than, precedes ...) make a group a *target* that is ordered against an
   *anchor*: the steps that follow when the relation is stated first ("Before C, go to A"; not
   past a break, nor an avoidance joined on by "and"), the relation before it in a chain ("A
   after B after C"), else the step before it ("Go to C, but only after A"). Against a forbidden
   anchor, ``until`` / ``before`` keep it away only until the target ("avoid C until A":
   ``!C U A``) and ``after`` forbids it after ("!F(A & F C)"); where the object kept away is
   visited too, the target has no place of its own in the written order. "only after" / "not
   before" also keep the anchor away until the target. "before that" / "before doing so" order
   a clause's steps before the step said just before it. A target that is already a step is the
   same visit, so relations may anchor a middle step from both sides.
3. **Order.** Otherwise steps follow each other as written; ``first`` / ``last`` (start with,
   end at, final stop ...) put a step at the front or the back; "through X" / "via X" (with its
   "and then Y") or "X on the way" behind a goal puts X before it, as does "On your way to D,
   X"; "in any order", "order does not matter" (and the like) let a group, or the steps before,
   be visited in any order; "separately", "also" and "at some point" let two steps be.
4. **Groups.** "A and B" and "A or B" follow the speaker model's ambiguities; "both", "in any
   order", "or both", "but not both", "one of" settle them. A clause-level "or" ("Go to A then
   B, or go to B then C", "A to C or B to C") makes alternatives. Quantifiers: "every object"
   (all not forbidden), "the others", "nothing except X" / "nowhere else" (X, and no other
   object; behind a goal, "touching nothing except X" allows X), "any room". "only" right
   before a visit's group or verb ("only touch A and B"), or behind a copula ("A is the only
   object you may touch"), forbids every other object.
5. **Pronouns** ("it", "there", "them", "doing so") stand for the group named before, so a
   label before a colon takes what is said of it ("A: avoid it").

6. **Corrections and reasons.** What follows the last self-correction ("no wait", "scratch that",
   "I mean", "other way round" ...) is the instruction; what came before is taken back, but for
   its avoidances of objects the correction does not name. A reason or consequence ("because",
   "since", "otherwise") asks for no visit; its prohibitions stand.

A word the reader does not know, in the clause of an object whose role it could decide, is
refused with its name (:class:`~crux_mj.errors.InstructionError`): it never silently becomes a
visit.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise, takewhile

from ..errors import InstructionError
from .clauses import tokenize
from .lexicon import split_words
from .meaning import CONDITIONS, Said, group_names, read_phrases
from .speaker import construction_weights

#: Quantifiers that ask for one object of a group and no other of it.
_ONLY_ONE = frozenset(("exactly one of", "only one of", "just one of", "a single one of", "precisely one of"))


#: Words that take back what was said before them: the instruction is what follows the last of them.
_CORRECTION = re.compile(
    r"(?i)(?:\.\.\.\s*no\b|\bno,?\s+wait\b|\bwait,?\s+no\b|\bscratch that\b|\bforget that\b|\bforget what i said\b"
    r"|\bmake that\b|\bno,?\s+make it\b|\bi meant\b(?!\s+it\b)|\bi mean\b(?!\s+it\b)|\bi got that backwards\b"
    r"|\blet me rephrase\b|\bon second thoughts?\b|\b(?:oops,?\s+)?(?:the\s+)?other way round\b|\bno,?\s+hold on\b"
    r"|\bcorrection\s*:|\bno,?\s+hang on\b|\bhang on,?\s+no\b|\bhmm+,?\s+no\b|\bactually,?\s+no\b"
    r"|\.\.\.\s*actually\b|\s-\s*actually\b|\bnever mind,|\bor rather\b|\bno,?\s+sorry\b)"
)
#: Words that put a step on the way to the goal before it.
_ON_THE_WAY = frozenset(("on the way", "along the way", "en route", "on your way", "on the route"))

_ON_YOUR_WAY_TO = frozenset(("on the way to", "on your way to", "en route to", "on its way to"))


@dataclass(eq=False)
class Node:
    """One visit: a group of objects and how they combine.

    ``combine`` is ``one``, ``and``, ``or`` or ``par`` (``parts`` visited in any order).
    ``ordered`` (an *and*) and ``exclusive`` (an *or*) are None until an ambiguity decides them,
    and ``and_choice`` / ``or_choice`` then index that ambiguity. ``first`` / ``last`` put the
    visit at the front or the back of the instruction.
    """

    objects: tuple[str, ...]
    combine: str = "one"
    ordered: bool | None = True
    exclusive: bool | None = False
    and_choice: int | None = None
    or_choice: int | None = None
    first: bool = False
    last: bool = False
    parts: tuple[Node, ...] = ()
    words: str = ""
    seq: bool = False  # an explicit sequence word ("then", "2)") was written in front of it
    any_order_run: bool = False  # "the order is up to you" said behind it: it and the steps before, any order


@dataclass(eq=False)
class Relation:
    """An order between two visits.

    Attributes:
        kind: ``after`` (the target comes before the anchor) or ``before`` (after it).
        anchor: The visit the relation is stated of.
        target: The visit it orders against the anchor.
        choice: For a new target behind a step in the middle of its sentence, the index of the
            ambiguity "the nearest step, or the whole sentence"; None: next to the anchor.
        new: The target is a visit of its own, placed next to the anchor; False: it is also a
            step, and the relation only orders the two.
    """

    kind: str
    anchor: Node
    target: Node
    choice: int | None
    new: bool
    inner: bool = False  # behind a step in the middle of its sentence: "nearest or whole" is ambiguous


@dataclass
class Structure:
    """Everything an instruction says, before its ambiguities are decided.

    Attributes:
        sentences: Each sentence's steps in written order.
        relations: The orders stated between visits, in written order.
        avoided: Objects never to touch.
        untils: ``(X, node)``: X is not touched until the node's visit (``!X U node``).
        not_after: ``(X, node)``: X is not touched after the node's visit.
        free: Visits with no place in the order: the target of "not X until Y" where X is visited too.
        alternatives: Clause-level "or": each entry is the branches, each a chain of steps.
        allowed: Objects excepted from "avoid all but ...": neither asked for nor forbidden.
        choices: Each ambiguity's readings and their weights (the speaker model's posterior).
        explanation: ``(what, words)``: which words said what.
        ignored: Words that said nothing.
    """

    sentences: list[list[Node]] = field(default_factory=list)
    relations: list[Relation] = field(default_factory=list)
    avoided: list[str] = field(default_factory=list)
    untils: list[tuple[str, Node]] = field(default_factory=list)
    not_after: list[tuple[str, Node]] = field(default_factory=list)
    free: list[Node] = field(default_factory=list)
    alternatives: list[list[list[Node]]] = field(default_factory=list)
    allowed: list[str] = field(default_factory=list)
    choices: list[dict[str, float]] = field(default_factory=list)
    explanation: list[tuple[str, str]] = field(default_factory=list)
    positions: list[int] = field(default_factory=list)  # where each explanation's words start, to sort them
    ignored: list[str] = field(default_factory=list)


def relate(instruction: str, labels: Sequence[str]) -> Structure:
    """The structure of ``instruction`` over objects ``labels`` (module docstring).

    Raises:
        InstructionError: For an object not in the arena, a word the reader does not know next to an
            object, a relation without its object, contradictory orders, or a visit to a forbidden object.
    """
    labels = tuple(labels)
    corrections = list(_CORRECTION.finditer(instruction))
    if corrections:
        return _corrected(instruction, corrections[-1], labels)
    tokens, said = read_phrases(instruction, labels)
    everything = [s for ss in said for s in ss]
    out = Structure()
    for sentence_said in said:
        if sentence_said:
            _sentence(sentence_said, out)
    _merge_any_order(out)
    _identities(out)
    _quantifiers(everything, out, labels)
    _ambiguities(out)
    out.ignored = [t.text for t in tokens if t.kind in ("FILLER", "UNKNOWN")]
    order = sorted(range(len(out.explanation)), key=lambda i: out.positions[i])
    out.explanation = [out.explanation[i] for i in order]
    return out


def _corrected(instruction: str, last: re.Match[str], labels: tuple[str, ...]) -> Structure:
    """ "Go to B. Hmm, no. Go to A instead.": what follows the ``last`` correction is the instruction; what came
    before is taken back, but for its avoidances of objects the correction does not name (in doubt, a prohibition
    stays)."""
    before, after = instruction[: last.start()], instruction[last.end() :].lstrip(" ,:;-.")
    if not any(ch.isalpha() for ch in after):
        raise InstructionError(
            f"the instruction takes back what it said ({last.group(0).strip()!r}) and says nothing after it"
        )
    tokens = tokenize(after, labels)
    named = {t.label for t in tokens if t.kind == "OBJ"}  # "B is fine" names B too
    said = [t for t in tokens if t.kind not in ("FILLER", "COMMA", "BREAK", "STOP")]
    if len(said) == 1 and said[0].kind == "OBJ":  # "Visit C first, then A - sorry, I mean B": B for the last object
        objects = [t for t in tokenize(before, labels) if t.kind == "OBJ"]
        if objects:
            words = split_words(before)
            words[objects[-1].start] = said[0].label
            return relate(" ".join(words), labels)
    placing = {t.kind for t in tokens} & {"FIRST", "LAST"}
    if placing and len(named) == 1:  # "Go to C, no hang on, A first": an amendment, A goes first
        return relate(before.rstrip(" ,;:-.") + ". " + after, labels)
    out = relate(after, labels)
    try:
        earlier = relate(before, labels)
    except InstructionError:
        earlier = None
    if earlier is not None and not (any(out.sentences) or out.alternatives) and (out.avoided or out.untils):
        earlier.avoided, earlier.untils = out.avoided, out.untils  # "Go to A and avoid B... actually, avoid C
        _explain_plain(earlier, "avoidances taken back", last.group(0).strip(), -1)  # instead": visits stay
        return earlier
    kept = [o for o in dict.fromkeys(earlier.avoided if earlier and not out.avoided else []) if o not in named]
    out.avoided += kept
    _explain_plain(out, f"taken back: {before.strip()!r}", last.group(0).strip(), -1)
    if kept:
        _explain_plain(out, "never " + ", ".join(kept) + " (said before the correction)", before.strip(), -1)
    return out


# ---- rules 2 and 3: a sentence's steps, relations and avoidances ------------------------------------------------
def _sentence(said: list[Said], out: Structure) -> None:
    """Read one sentence's phrases into ``out``: its steps in written order, its relations and avoidances."""
    live = [s for s in said if not s.dropped]
    for s in live:  # "A: avoid it": the label was the topic of what follows, not a visit
        ref = s.ref
        if ref is not None and s.polarity == "avoid" and ref.role == "bare" and ref.relation is None:
            ref.topic = True
    steps: list[Said] = []
    for s in live:
        if s.relation == "between":  # "C goes between A and B": A before C, and B after it
            objects = _named(s)
            if len(objects) != 2:
                raise InstructionError(f"'{_words_of(s)}' needs two objects to be between, e.g. 'between A and B'")
            s.node, s.new = Node(objects[:1], words=_words_of(s)), True
            s.other = Node(objects[1:], words=_words_of(s))
        elif s.relation is not None:
            known = s.ref.node if s.ref is not None else None
            s.node, s.new = (known, False) if known is not None else (_node(s), True)
            if s.new:
                s.node.first = s.node.last = False
        elif s.polarity == "avoid" or s.topic:
            continue
        elif s.ref is not None:
            if _pronoun(s, out):
                steps.append(s)
        elif s.polarity in ("visit", "postpone"):
            s.node = _node(s)
            steps.append(s)
            _explain(out, f"visit {_describe(s.node)}" + _place(s.node), s)
        elif s.polarity == "allowed":
            out.allowed.extend(s.phrase.group.objects)
            _explain(out, f"{group_names(s.phrase.group)} allowed", s)
        else:
            what = "only mentioned" if s.polarity == "mention" else "not required"  # a reason, a statement
            _explain(out, f"{group_names(s.phrase.group)} is {what}", s)
    for k, s in enumerate(live):
        if s.relation is not None:
            _anchor(live, k, s)
        elif k > 0 and live[k - 1].relation is not None and live[k - 1].anchors and s in steps and _continues(s):
            s.relation, s.anchors, s.new = live[k - 1].relation, live[k - 1].anchors, True
            steps.remove(s)  # "Finish at A after going to B and then C": C is also before A
    anchored = {id(a) for s in live if s.relation is not None for a in s.anchors}
    for s in live:  # an avoidance qualified by a relation ("avoid C until A") is not for the whole episode
        if s.polarity == "avoid" and s.relation is None and id(s) not in anchored:
            if s.phrase.group.quantifier in ("ALL", "REST", "ANY") and s.ref is None:
                s.avoid_others = True  # "stay away from the others": every object not to be visited
                _explain(out, "never any other object", s)
                continue
            objects = _named(s)
            earlier = [x.node for x in steps if live.index(x) < live.index(s)] or [
                n for sentence in out.sentences for n in sentence
            ]
            before_that = any(t.kind == "PRE" and "way" not in t.text.lower() for t in s.own + s.phrase.post)
            if before_that and earlier:  # "Get to A. Don't go to C before that.": not C until A ("on the way"
                # there" keeps its avoidance for the whole episode)
                out.untils += [(x, earlier[-1]) for x in objects]
                _explain(out, f"not {' or '.join(objects)} until {_describe(earlier[-1])}", s)
                continue
            _avoid(objects, s, out)
    for s in live:
        if s.relation is not None:
            _relate(s, steps, out)
    breaks = sorted(
        t.start for x in live for t in x.phrase.prefix + x.phrase.post if t.kind in ("BREAK", "COMMA", "NUM")
    )
    for s in live:
        if s.pre and s.node is not None:
            _pre(s, steps, breaks, out)
    for a, b in pairwise(steps):
        word = next((t for t in reversed(b.phrase.prefix) if t.kind in ("SEQ", "ORDINAL", "NUM")), None)
        if word is not None and not b.alt:
            _explain_plain(out, f"{_describe(a.node)} before {_describe(b.node)}", word.text, word.start)
    for s in steps:
        _dangling(s, steps, out)
    _in_between(steps, out)
    _bullets(live, steps)
    _waypoints(live, steps, out)
    _separately(steps)
    if steps and steps[0].separately and out.sentences and out.sentences[-1]:  # "Visit C. Also visit B."
        previous = out.sentences[-1][-1]
        out.sentences[-1][-1] = Node((), combine="par", parts=(previous, steps[0].node), seq=previous.seq)
        steps.pop(0)
    nodes = [s.node for s in steps]
    for r in out.relations:  # a new target behind a step in the middle of its sentence: nearest, or the whole?
        if r.inner and r.anchor in nodes:
            k = nodes.index(r.anchor)
            r.inner = (r.kind == "after" and k > 0) or (r.kind == "before" and k < len(nodes) - 1)
    visited = {o for sentence in out.sentences for n in sentence for o in _objects(n)}
    for s in list(steps):  # "Visit B and C. Do not go to C until A.": A is ordered by the until alone, not after C
        if s.relation not in ("until", "before") or not s.anchors or not all(a.polarity == "avoid" for a in s.anchors):
            continue
        kept = {o for a in s.anchors for o in _named(a)}
        if kept <= visited | {o for x in steps if x is not s and x.node is not None for o in _objects(x.node)}:
            steps.remove(s)
            out.free.append(s.node)
    _alternatives(steps, out)


def _pronoun(s: Said, out: Structure) -> bool:
    """A pronoun that is not a relation's target: "avoid it", "go there", "do it after B". Returns whether it
    is a visit of its own (its referent was only a topic, or only mentioned)."""
    ref = s.ref
    if s.polarity == "avoid":
        _avoid(ref.phrase.group.objects, s, out)
        return False
    if s.polarity not in ("visit", "postpone"):
        return False
    if ref.topic or ref.node is None:  # "B: go there": the topic is visited; so is a group only mentioned
        if ref.polarity == "avoid":
            raise InstructionError(
                f"the instruction says to avoid {group_names(ref.phrase.group)} and then to visit {s.phrase.group.pronoun.text!r}"
            )
        ref.topic = False
        s.node = _node(ref)
        if s.phrase.group.pronoun.text.lower().split()[0] in ("one", "either", "any") and len(s.node.objects) > 1:
            s.node.combine, s.node.exclusive, s.node.or_choice = "or", None, None  # "just visit one of them"
        s.node.first, s.node.last = s.first, s.last
        s.node.seq = s.seq
        ref.node = s.node
        _explain(out, f"visit {_describe(s.node)}", s)
        return True
    ref.node.first = ref.node.first or s.first
    ref.node.last = ref.node.last or s.last
    said = {t.kind for t in s.modifiers + s.own}
    if ref.node.combine == "and" and said & {"IN_ORDER", "ANY_ORDER"}:  # "B, C, A. Do them in order."
        ref.node.ordered, ref.node.and_choice = "IN_ORDER" in said, None
    if ref.node.combine == "or" and said & {"NOT_BOTH", "OR_BOTH"}:  # "A or C, but never both of them"
        ref.node.exclusive, ref.node.or_choice = "NOT_BOTH" in said, None
    s.node = ref.node
    return False


def _node(s: Said) -> Node:
    """The visit a phrase names, with its group's combination and its place (first / last)."""
    group = s.phrase.group
    kinds = (
        {t.kind for t in s.own} | {t.kind for t in s.modifiers} | {t.kind for t in s.phrase.prefix if t.kind == "BOTH"}
    )
    node = Node(group.objects, first=s.first, last=s.last, words=_words_of(s), seq=s.seq)
    node.any_order_run = "ANY_ORDER" in kinds and len(group.objects) == 1
    if group.quantifier:
        node.combine = group.quantifier.lower()  # expanded by _quantifiers
        node.ordered = "IN_ORDER" in kinds
        return node
    if len(group.objects) == 1:
        return node
    if "OR" in group.joins or "NOR" in group.joins or "ANY" in kinds:
        node.combine = "or"
        only_one = any(t.kind == "ANY" and t.text.lower() in _ONLY_ONE for t in s.own + s.modifiers)
        node.exclusive = (
            True if "NOT_BOTH" in kinds or only_one else False if ("ANY" in kinds or "OR_BOTH" in kinds) else None
        )
        return node
    node.combine = "and"
    if "IN_ORDER" in kinds:
        node.ordered = True
    elif "BOTH" in kinds or "ANY_ORDER" in kinds or "ALL" in kinds:
        node.ordered = False
    else:
        node.ordered = None
    return node


def _words_of(s: Said) -> str:
    """The words that said what a phrase says (fillers and punctuation are listed as ignored instead)."""
    tokens = [t for t in s.own + s.phrase.group.tokens + s.phrase.post if t.start >= 0]
    shown = [t for t in tokens if t.kind not in ("COMMA", "BREAK", "FILLER", "UNKNOWN")] or tokens
    return " ".join(t.text for t in sorted(shown, key=lambda t: t.start))


def _describe(node: Node) -> str:
    if node.combine == "par":
        return "(" + ", ".join(_describe(p) for p in node.parts) + ") in any order"
    if node.combine in ("all", "rest", "none", "any"):
        return {"all": "every object", "rest": "the others", "none": "nothing", "any": "any object"}[node.combine]
    if node.combine == "or":
        return " or ".join(node.objects)
    if node.combine == "and":
        order = {True: ", in that order", False: " in any order", None: ""}[node.ordered]
        return " and ".join(node.objects) + order
    return node.objects[0]


def _place(node: Node) -> str:
    return " first" if node.first else " last" if node.last else ""


def _explain(out: Structure, what: str, s: Said) -> None:
    out.explanation.append((what, _words_of(s)))
    out.positions.append(s.phrase.group.tokens[0].start)


def _avoid(objects: tuple[str, ...], s: Said, out: Structure) -> None:
    if not objects:
        return
    out.avoided.extend(objects)
    _explain(out, "never " + " and never ".join(objects), s)


def _anchor(live: list[Said], k: int, s: Said) -> None:
    """What a relation phrase qualifies (rule 2): the steps after it, the relation before it, or the step before."""
    previous = live[k - 1] if k > 0 else None
    between = (previous.phrase.post if previous is not None else []) + s.phrase.prefix
    joined = any(t.kind == "AND" or t.text.lower() in ("but", "and") for t in between)
    if previous is not None and previous.relation is not None and previous.front and joined and not s.clause_start:
        s.anchors, s.front = list(previous.anchors), True  # "After A but before C, pay B a visit": both about B
        return
    if (
        previous is not None
        and previous.relation is not None
        and not s.clause_start
        and all(t.kind in ("AFTER", "BEFORE", "UNTIL", "FILLER", "VISIT", "ONLY") for t in s.phrase.prefix)
        and not any(t.text.lower() in ("but", "yet", "though", "and") for t in previous.phrase.post + s.phrase.prefix)
    ):
        s.anchors = [previous]  # "A after B after C": C is before B
        return
    later = [x for x in live[k + 1 :] if x.relation is None]
    if s.clause_start and later and _opens_clause(live, later[0]) and not _after_semicolon(later[0]):
        s.front = True
        first = live.index(later[0])
        for x in live[first:]:
            if (
                x.relation is not None
                or x.pre
                or (x is not later[0] and (_opens_new_clause(x) or x.polarity == "avoid"))
            ):
                break  # past a break, or at an avoidance joined on ("and keep clear of C"): for the whole episode
            if x.node is not None or x.polarity == "avoid":
                s.anchors.append(x)
        return
    joined = any(t.kind == "AND" for t in s.phrase.prefix)  # "avoid A ... and having visited B": not about A
    before = [
        x for x in live[:k] if x.relation is None and (x.node is not None or (x.polarity == "avoid" and not joined))
    ]
    if before:
        s.anchors = [before[-1]]


def _continues(s: Said) -> bool:
    """Whether a step goes on a relation's target by a sequence word alone ("after B and then C")."""
    kinds = {t.kind for t in s.phrase.prefix}
    if any(t.text.lower() == "followed by" for t in s.phrase.prefix):
        return False  # "C is preceded by B and followed by A": the passive speaks of the subject, C
    return "SEQ" in kinds and not kinds & {"COMMA", "BREAK", "NUM"} and not s.first and not s.last


def _opens_clause(live: list[Said], x: Said) -> bool:
    """Whether ``x`` can be the step a relation stated in front of it qualifies ("Before C, go to A"): no
    conjunction or sequence word joins it to what came before."""
    return not any(
        t.kind in ("AND", "OR", "SEQ", "ORDINAL", "NUM") or t.text.lower() in ("but", "and") for t in x.phrase.prefix
    )


def _after_semicolon(x: Said) -> bool:
    return any(t.text == ";" for t in x.phrase.prefix)


def _opens_new_clause(x: Said) -> bool:
    return any(t.kind in ("BREAK", "NUM") for t in x.phrase.prefix)


def _relate(s: Said, steps: list[Said], out: Structure) -> None:
    """Record what a relation phrase says of its anchors (rule 2)."""
    target = s.node
    if not s.anchors:  # "Until you reach C.": nothing to qualify, its object is simply a visit
        steps.insert(_position(steps, s), s)
        _explain(out, f"visit {_describe(target)}", s)
        return
    visits = [a for a in s.anchors if a.node is not None and a.polarity != "postpone"]
    if s.word.lower() == "unless" and visits:  # "go to A unless C ...": what does it ask of C?
        raise InstructionError(
            f"'{_words_of(s)}' says 'unless' of a visit, and the reader cannot tell what it asks; "
            "say it as an order or a prohibition, e.g. 'visit A after C' or 'never touch C'"
        )
    if s.word.lower() == "unless":  # "avoid C unless you have been to A": until A
        pass
    elif s.word.lower() in CONDITIONS and any(a.polarity == "avoid" for a in s.anchors):
        # "avoid A, as long as you end at C": a condition is no time limit on the avoidance
        for a in s.anchors:
            if a.polarity == "avoid":
                _avoid(_named(a), a, out)
        s.anchors = visits
        if not visits:
            steps.insert(_position(steps, s), s)
            _explain(out, f"visit {_describe(target)}", s)
            return
    if any(a.polarity == "avoid" for a in s.anchors):
        for a in s.anchors:
            if a.polarity != "avoid":
                continue
            objects = _named(a)
            if s.relation in ("until", "before"):
                out.untils += [(x, target) for x in objects]
                _explain(out, f"not {' or '.join(objects)} until {_describe(target)}", s)
            else:
                out.not_after += [(x, target) for x in objects]
                _explain(out, f"not {' or '.join(objects)} after {_describe(target)}", s)
        if s.new and not visits:  # "avoid C until A": A is a visit, where it is written; with visits among the
            steps.insert(_position(steps, s), s)  # anchors, the order below places it
        if not visits and not any(a.polarity == "postpone" for a in s.anchors):
            return
    for a in s.anchors:
        if a.polarity == "postpone":  # "hold off on D until A": D after A, and not before it
            out.untils += [(x, target) for x in a.node.objects]
            visits_after = Relation("after", a.node, target, None, s.new)
            out.relations.append(visits_after)
            _explain(out, f"{_describe(target)} before {_describe(a.node)}, not {_describe(a.node)} before it", s)
    visits = [a for a in visits if a.polarity != "postpone"]
    if not visits:
        return
    if s.relation == "between":
        for a in visits:
            out.relations.append(Relation("after", a.node, target, None, True))
            out.relations.append(Relation("before", a.node, s.other, None, True))
            _explain(out, f"{_describe(target)} before {_describe(a.node)} before {_describe(s.other)}", s)
        return
    kind = "after" if s.relation == "after" else "before"  # "after": the target comes first
    anchor = visits[0] if kind == "after" else visits[-1]
    behind = not s.front and len(s.anchors) == 1 and s.anchors[0].relation is None
    out.relations.append(Relation(kind, anchor.node, target, None, s.new, inner=behind and s.new))
    for a in visits:
        if a is not anchor:
            out.relations.append(Relation(kind, a.node, target, None, False))
    if kind == "after":
        _explain(out, f"{_describe(target)} before {_describe(anchor.node)}", s)
    else:
        _explain(out, f"{_describe(anchor.node)} before {_describe(target)}", s)
    if s.strict:  # "only after B": not before it either
        for a in visits:
            out.untils += [(x, target) for x in a.node.objects]
        _explain(out, f"not {_describe(anchor.node)} until {_describe(target)}", s)


def _position(steps: list[Said], s: Said) -> int:
    """Where ``s`` goes among ``steps`` to keep the written order."""
    start = s.phrase.group.tokens[0].start
    return sum(1 for x in steps if x.phrase.group.tokens[0].start < start)


def _pre(s: Said, steps: list[Said], breaks: list[int], out: Structure) -> None:
    """ "Before that, go to C" / "C before doing so": the clause's steps before the step said before the clause."""

    def start(x: Said) -> int:
        return x.phrase.group.tokens[0].start

    def same_clause(x: Said) -> bool:
        a, b = sorted((start(x), start(s)))
        return not any(a < p < b for p in breaks)

    clause = [x for x in steps if same_clause(x)] or [s]
    earlier = [x for x in steps if x not in clause and start(x) < start(s)]
    if earlier:
        target = earlier[-1].node
    elif out.sentences and out.sentences[-1]:
        target = out.sentences[-1][-1]
    else:
        raise InstructionError(f"'{_words_of(s)}' says 'before that', but no step is said before it")
    for x in clause:
        out.relations.append(Relation("before", x.node, target, None, False))
    _explain(out, f"{', '.join(_describe(x.node) for x in clause)} before {_describe(target)}", s)


#: Headings of a list that name a sequence.
_SEQUENCE_HEADINGS = frozenset(
    ("steps", "step", "route", "itinerary", "sequence", "order", "plan", "schedule", "tour", "path", "journey")
)


def _bullets(live: list[Said], steps: list[Said]) -> None:
    """ "To do: - go to B - go to C - don't go to A": a list of dashed items after a colon, with no order word, is
    visited in any order."""
    if len(steps) < 2 or not live or not any(t.text == ":" for t in live[0].phrase.prefix):
        return
    items = [[t for t in x.phrase.prefix if t.kind != "FILLER"] for x in live]
    dashed = all(any(t.text in ("-", ";") for t in prefix) for prefix in items[1:]) and any(
        t.text in ("-", ":") for t in items[0]
    )  # "Tasks: visit A; visit C; avoid B." too
    heading = {t.text.lower() for t in live[0].phrase.prefix}  # "Steps:", "Route:" are in order; "To do:" is not
    ordered = bool(heading & _SEQUENCE_HEADINGS) or any(
        t.kind in ("SEQ", "ORDINAL", "NUM", "FIRST", "LAST", "IN_ORDER") for prefix in items for t in prefix
    )
    if dashed and not ordered and all(x.relation is None for x in live):
        parts = tuple(x.node for x in steps)
        steps[:] = [steps[0]]
        steps[0].node = Node((), combine="par", parts=parts, seq=parts[0].seq)


def _in_between(steps: list[Said], out: Structure) -> None:
    """ "Go to A, then C, with B in the middle": a step said to be in between goes between the two steps before it."""
    for k, s in enumerate(list(steps)):
        words = {t.text.lower() for t in s.phrase.post}
        if k >= 2 and s.relation is None and words & {"in between", "in the middle", "between"}:
            steps.insert(k - 1, steps.pop(k))
            _explain(
                out, f"{_describe(s.node)} between {_describe(steps[k - 2].node)} and {_describe(steps[k].node)}", s
            )


def _dangling(s: Said, steps: list[Said], out: Structure) -> None:
    """ "C comes after.": a relation word with no object of its own is about the step said before."""
    word = next((t for t in s.phrase.post if t.kind in ("AFTER", "BEFORE")), None)
    if word is None:
        return
    earlier = steps[: steps.index(s)]
    previous = earlier[-1].node if earlier else out.sentences[-1][-1] if out.sentences and out.sentences[-1] else None
    if previous is None:
        raise InstructionError(f"'{word.text}' is not followed by an object, and no step is said before it")
    out.relations.append(Relation(word.kind.lower(), s.node, previous, None, False))
    _explain(
        out,
        f"{_describe(previous)} before {_describe(s.node)}"
        if word.kind == "AFTER"
        else f"{_describe(s.node)} before {_describe(previous)}",
        s,
    )


def _waypoints(live: list[Said], steps: list[Said], out: Structure) -> None:
    """ "Go to C through D": a waypoint said behind its goal, with no "then" between, comes before the goal."""
    first = live[0] if live else None
    if (
        first in steps
        and len(steps) > 1
        and first.clause_start
        and _on_your_way_to(first)
        and len(live) > 1
        and live[1] is steps[1]
        and steps[1].polarity == "visit"
        and not (steps[1].seq or steps[1].first or steps[1].last)
    ):
        steps.remove(first)  # "On your way to D, swing by B": D after the step that follows
        out.relations.append(Relation("before", steps[0].node, first.node, None, True))
        _explain(out, f"{_describe(steps[0].node)} on the way to {_describe(first.node)}", first)
    if live and live[0] in steps and _on_the_way(live[0]) and out.sentences and out.sentences[-1]:
        s, goal = live[0], out.sentences[-1][-1]  # "Going to A? Stop at C en route.": on the way to A
        steps.remove(s)
        out.relations.append(Relation("after", goal, s.node, None, True))
        _explain(out, f"{_describe(s.node)} on the way to {_describe(goal)}", s)
    for k, s in enumerate(live):
        if not (s.role == "path" or _on_the_way(s)) or s not in steps or s.seq or k == 0:
            continue
        if _own_clause(s) and not _on_the_way(s):
            continue  # "Stop by B, and also by D": a clause of its own, not the way to B
        j = k - 1
        while j > 0 and live[j].polarity == "avoid" and live[j].role == "path":
            j -= 1  # "Do not enter B through D but by A": the way not taken stands between the goal and the way
        goal = live[j]
        if goal not in steps or goal.role == "path":
            continue
        following = live[k + 1] if k + 1 < len(live) else None
        if following is not None and following in steps and following.role != "path" and not following.seq:
            continue  # "through D to C": the goal follows
        way = [s] + list(takewhile(lambda x: x in steps and _continues(x) and x.role == "bare", live[k + 1 :]))
        for x in way:  # "Reach A, routing through B and then C": C is on the way too
            steps.remove(x)
            out.relations.append(Relation("after", goal.node, x.node, None, True))
            _explain(out, f"{_describe(x.node)} on the way to {_describe(goal.node)}", x)


def _named(s: Said) -> tuple[str, ...]:
    """The objects a phrase names: its group's, or for a pronoun its referent's."""
    return s.ref.phrase.group.objects if s.ref is not None else s.phrase.group.objects


def _objects(node: Node) -> tuple[str, ...]:
    """The objects a step visits, its parts' included."""
    return node.objects + tuple(o for p in node.parts for o in _objects(p))


def _own_clause(s: Said) -> bool:
    """Whether "also" joins the phrase on as a step of its own ("and also by D")."""
    return any(t.kind == "SEPARATELY" or t.text.lower() == "and also" for t in s.phrase.prefix)


def _on_the_way(s: Said) -> bool:
    """Whether the phrase says it is on the way ("a detour through B on the way")."""
    return any(t.text.lower() in _ON_THE_WAY for t in s.own + s.phrase.post)


def _on_your_way_to(s: Said) -> bool:
    """Whether the phrase's role is "on your way to" (or "en route to" ...)."""
    return any(t.kind == "VISIT" and t.text.lower() in _ON_YOUR_WAY_TO for t in s.own)


def _separately(steps: list[Said]) -> None:
    """ "Touch A or B, and separately touch C": the two steps in any order."""
    for k in range(len(steps) - 1, 0, -1):
        s = steps[k]
        if not s.separately:
            continue
        previous = steps[k - 1]
        merged = Node((), combine="par", parts=(previous.node, s.node), seq=previous.node.seq)
        previous.node = merged
        del steps[k]


def _alternatives(steps: list[Said], out: Structure) -> None:
    """A clause-level "or" between steps: one step each side is one alternative group; longer ones are branches."""
    branches: list[list[Said]] = [[]]
    for s in steps:
        if s.alt and branches[-1]:
            branches.append([])
        branches[-1].append(s)
    if len(branches) == 1:
        out.sentences.append([s.node for s in steps])
        return
    if all(len(b) == 1 and b[0].node.combine in ("one", "or") for b in branches):
        objects = tuple(o for b in branches for o in b[0].node.objects)
        node = Node(objects, combine="or", exclusive=None, first=branches[0][0].node.first, seq=branches[0][0].node.seq)
        out.sentences.append([node])
        return
    out.alternatives.append([[s.node for s in b] for b in branches])
    out.sentences.append([])


# ---- across sentences: any order, the same visit, quantifiers, ambiguities ----------------------------------------------
def _merge_any_order(out: Structure) -> None:
    """ "Go to A. Also go to C. The order is up to you.": the steps back to the last sequence word, in any order."""
    flat = [n for sentence in out.sentences for n in sentence]
    merged: dict[int, Node] = {}  # a step's id -> the step in any order that took it
    for pos, node in enumerate(flat):
        if not node.any_order_run or id(node) in merged:
            continue
        run = [node]
        for q in range(pos - 1, -1, -1):
            if run[-1].seq or id(flat[q]) in merged:
                break
            run.append(flat[q])
        if len(run) < 2:
            continue
        parts = tuple(reversed(run))
        together = Node((), combine="par", parts=parts, seq=parts[0].seq, first=parts[0].first)
        for part in parts:
            merged[id(part)] = together
        for r in out.relations:
            r.anchor = merged.get(id(r.anchor), r.anchor)
            r.target = merged.get(id(r.target), r.target)
    placed: set[int] = set()
    sentences = []
    for sentence in out.sentences:
        kept = []
        for n in sentence:
            n = merged.get(id(n), n)
            if id(n) not in placed:
                placed.add(id(n))
                kept.append(n)
        sentences.append(kept)
    out.sentences = sentences


def _identities(out: Structure) -> None:
    """A relation's target that is also a step, or an earlier relation's target, is the same visit: the relation
    only orders the two ("After B go to C; before B go to A")."""
    placed = [n for sentence in out.sentences for n in sentence]
    for r in out.relations:
        if not r.new:
            continue
        same = [
            n
            for n in placed
            if n is not r.anchor
            and n is not r.target
            and n.combine == r.target.combine
            and set(n.objects) == set(r.target.objects)
            and n.objects
        ]
        if not same:
            placed.append(r.target)
            continue
        old = r.target
        r.target, r.new, r.inner = same[0], False, False
        for other in out.relations:
            if other.anchor is old:
                other.anchor = same[0]
            if other.target is old:
                other.target = same[0]
        out.untils = [(x, same[0] if n is old else n) for x, n in out.untils]
        out.not_after = [(x, same[0] if n is old else n) for x, n in out.not_after]


def _quantifiers(everything: list[Said], out: Structure, labels: tuple[str, ...]) -> None:
    """Expand "every object", "the others", "any room", "nothing else"; drop forbidden alternatives; refuse a
    visit to a forbidden object."""
    avoided = set(out.avoided)
    nodes = _all_nodes(out)
    named = {o for n in nodes for o in n.objects}
    for n in nodes:
        if n.combine == "all":
            n.objects, n.combine = tuple(o for o in labels if o not in avoided), "and"
        elif n.combine == "rest":
            n.objects, n.combine = tuple(o for o in labels if o not in avoided and o not in named), "and"
        elif n.combine == "any":
            n.objects, n.combine, n.exclusive = tuple(o for o in labels if o not in avoided), "or", False
        elif n.combine == "none":
            n.objects = ()
        if n.combine == "and" and n.ordered is False and len(n.objects) == 1:
            n.combine = "one"
    if any(s.avoid_others or (s.phrase.group.quantifier == "NONE" and s.polarity == "visit") for s in everything):
        visited = {o for n in _all_nodes(out) for o in n.objects}
        out.avoided += [o for o in labels if o not in visited and o not in avoided and o not in out.allowed]
        _explain_plain(
            out, "never " + ", ".join(o for o in labels if o not in visited and o not in out.allowed), "nothing else"
        )
        avoided = set(out.avoided)
    for n in _all_nodes(out):
        if n.combine == "or" and avoided & set(n.objects):
            n.objects = tuple(o for o in n.objects if o not in avoided)
            if len(n.objects) == 1:
                n.combine = "one"
        both = sorted(avoided & set(n.objects))
        if both:
            raise InstructionError(
                f"the instruction is contradictory: it asks to visit {both[0]!r} and never to touch it"
            )

    def named(n: Node) -> bool:
        return bool(n.objects or n.parts)

    for n in _all_nodes(out):
        n.parts = tuple(p for p in n.parts if named(p))
    out.sentences = [[n for n in sentence if named(n)] for sentence in out.sentences]
    out.relations = [r for r in out.relations if named(r.target) and named(r.anchor)]
    out.untils = [(x, n) for x, n in out.untils if named(n)]
    out.not_after = [(x, n) for x, n in out.not_after if named(n)]
    out.alternatives = [[[n for n in b if named(n)] for b in branches] for branches in out.alternatives]
    out.alternatives = [
        [b for b in branches if b] for branches in out.alternatives if sum(1 for b in branches if b) > 0
    ]


def _explain_plain(out: Structure, what: str, words: str, position: int = 10**9) -> None:
    out.explanation.append((what, words))
    out.positions.append(position)


def _all_nodes(out: Structure) -> list[Node]:
    seen: dict[int, Node] = {}

    def add(n: Node) -> None:
        seen.setdefault(id(n), n)
        for p in n.parts:
            add(p)

    for sentence in out.sentences:
        for n in sentence:
            add(n)
    for r in out.relations:
        add(r.anchor)
        add(r.target)
    for alternative in out.alternatives:
        for branch in alternative:
            for n in branch:
                add(n)
    for _, n in out.untils + out.not_after:
        add(n)
    return list(seen.values())


def _ambiguities(out: Structure) -> None:
    """Number the ambiguities in order of appearance: each step's *or* and *and*, then its relations' attachments."""
    weights = construction_weights()

    def choose(construction: str) -> int:
        out.choices.append(weights[construction])
        return len(out.choices) - 1

    def node(n: Node) -> None:
        if n.combine == "or" and n.exclusive is None and n.or_choice is None:
            n.or_choice = choose("or")
        if n.combine == "and" and n.ordered is None and n.and_choice is None:
            n.and_choice = choose("and")
        for p in n.parts:
            node(p)

    done: set[int] = set()
    for sentence in out.sentences:
        for n in sentence:
            node(n)
            for r in out.relations:
                if r.anchor is n and id(r) not in done:
                    done.add(id(r))
                    if r.inner and r.new:
                        r.choice = choose("after")
    for n in _all_nodes(out):
        node(n)
