"""From text to phrases: tokens, groups of objects, and the words in front of and behind each group.

A *group* is the objects a stretch of text names together: ``A``; ``A, B and C``; ``either A or
B``; a quantifier (``every object``, ``nothing else``, ``any room``); or a pronoun (``it``,
``there``) standing for the group named before it. Objects join one group when only list words
lie between them (commas, and, or, nor, the) or the same verb or preposition again ("to A and to
B", "through A or through B").

A *phrase* is a group with the words in front of it since the group before (``prefix``) and the
words right behind it that can only be about it (``post``: "first", "in any order", "is off
limits", "if you like" ...). :mod:`crux_mj.language.relations` reads what a phrase says.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from .lexicon import Token, is_enumerator, phrase_at, split_words, word_kind
from .objects import find_objects

#: Kinds that end the words about one group and start those about the next.
RESETS = frozenset(("BREAK", "NUM", "SEQ", "ORDINAL"))
#: Kinds that may stand right behind a group and be about it.
_POST = frozenset(
    ("FILLER", "UNKNOWN", "COPULA", "BOTH", "EITHER", "ALL", "FIRST", "LAST", "ORDINAL", "ANY_ORDER", "IN_ORDER", "OR_BOTH", "NOT_BOTH",
     "OPTIONAL", "PERMIT", "SEPARATELY", "ONLY")
)  # fmt: skip
#: Kinds that right behind a group are about it even when the next group's words follow without a joint.
_ADJACENT = frozenset(
    ("FIRST", "LAST", "ORDINAL", "ANY_ORDER", "IN_ORDER", "OR_BOTH", "NOT_BOTH", "OPTIONAL", "SEPARATELY")
)
#: Kinds that give the group after them its role.
_ROLES = frozenset(("VISIT", "PATH", "NEG", "POSTPONE", "FIRST", "LAST", "AFTER", "BEFORE", "UNTIL", "BETWEEN", "PRE"))
#: Kinds that join clauses: words about a group stop at them.
_JOINTS = frozenset(("COMMA", "BREAK", "SEQ", "AND", "OR", "NUM", "ORDINAL", "STOP"))
#: Negations said of an object behind it, with or without a copula ("give A a wide berth", "leave B alone").
_PREDICATES = frozenset(
    (
        "a wide berth", "wide berth", "a miss", "alone", "left alone", "leave alone", "untouched", "unvisited", "off limits",
        "out of bounds", "forbidden", "prohibited", "banned", "taboo", "no go", "lava", "dangerous", "hazardous",
        "unsafe", "closed", "blocked", "broken", "restricted", "toxic", "repaired", "under repair", "out of order",
        "out of the question", "avoided", "not allowed", "disallowed", "at a distance",
    )
)  # fmt: skip
#: Kinds that, behind a group and after a copula ("A is off limits", "A must be reached"), are about it.
_AFTER_COPULA = frozenset(("NEG", "VISIT", "PATH", "ANY"))
#: Kinds that, at the very end of a sentence with nothing after them, are about the group before ("C comes after").
_DANGLING = frozenset(("AFTER", "BEFORE", "PRE", "SEQ", "BETWEEN"))
#: Words that repeated between two objects keep them in one group ("to A and to B").
_GLUE = frozenset(("COMMA", "AND", "OR", "NOR"))
#: The only fillers a list may hold between its objects ("A, B and the C", "the A site and the D site");
#: "but" and the like end it.
_IN_LISTS = frozenset(
    ("the", "also", "then also", "of course", "site", "room", "box", "area", "object", "spot", "station", "zone",
     "square", "location", "point", "place", "cell", "marker", "tile", "checkpoint", "waypoint")
)  # fmt: skip
_BEFORE_LIST = frozenset(("the", "of", "of the", "these", "those", "objects", "rooms", "places", "three", "four"))
#: Conjunctions that never stand right before an object; there, they are some other word mistyped.
_CONJUNCTIONS = frozenset(("though", "although", "however"))
_SUBJECT_VERBS = frozenset(("has", "have", "had", "needs", "need", "does", "did", "do", "will", "would", "gets"))
_QUANTIFIERS = frozenset(("ALL", "REST", "NONE", "ANY"))
#: Fillers after which "there is" starts a clause ("so there is a hazard at C").
_CLAUSE_OPENERS = frozenset(("so", "because", "since", "but", "as", "if", "while", "that", "and so", "though", "yet"))
#: Prepositions that put a quantifier's things at an object ("anything at C", "everything in B").
_AT = frozenset(("at", "in", "on", "from", "to", "inside", "near", "by"))
#: Negations that are a copula and a negation in one ("is not", "must not", "can't").
_COPULAS = frozenset(
    ("is", "isn't", "isnt", "are", "aren't", "arent", "must", "mustn't", "mustnt", "should", "shouldn't", "shouldnt",
     "may", "cannot", "can't", "cant", "can", "will", "won't")
)  # fmt: skip


@dataclass
class Group:
    """Objects named together.

    Attributes:
        objects: The labels, in the order written (empty for a quantifier or a pronoun).
        joins: The list words between them: kinds among ``COMMA``, ``AND``, ``OR``, ``NOR``.
        quantifier: ``ALL``, ``REST``, ``NONE`` or ``ANY`` for a quantifier group, else "".
        pronoun: The pronoun's token for a pronoun group, else None.
        tokens: The group's tokens.
    """

    objects: tuple[str, ...]
    joins: frozenset[str] = frozenset()
    quantifier: str = ""
    pronoun: Token | None = None
    tokens: list[Token] = field(default_factory=list)


@dataclass
class Phrase:
    """A group with the words in front of it (since the group before) and those behind it about it."""

    prefix: list[Token]
    group: Group
    post: list[Token]
    sentence: int


@dataclass
class Sentence:
    """A sentence's phrases, and the words after its last phrase that are about no group in particular."""

    phrases: list[Phrase]
    trailing: list[Token]


def tokenize(text: str, labels: Sequence[str]) -> list[Token]:
    """The tokens of ``text``: objects (``OBJ``, via :func:`~crux_mj.language.objects.find_objects`), known phrases
    (longest first), punctuation, list numbers, and ``UNKNOWN`` words.

    Raises:
        InstructionError: If a word names an object the arena does not have.
    """
    words = split_words(text)
    objects = find_objects(words, labels)
    tokens: list[Token] = []
    i = 0
    while i < len(words):
        if i in objects:
            tokens.append(Token("OBJ", words[i], i, i + 1, objects[i]))
            i += 1
            continue
        if is_enumerator(words, i):
            tokens.append(Token("NUM", words[i], i, i + 1))
            i += 1
            continue
        kind = word_kind(words[i])
        if kind in ("COMMA", "BREAK", "STOP", "NUM"):
            tokens.append(Token(kind, words[i], i, i + 1))
            i += 1
            continue
        kind, n = phrase_at(words, i, set(objects))
        mistyped = kind == "FILLER" and words[i].lower() in _CONJUNCTIONS and i + n in objects
        if mistyped and tokens and tokens[-1].kind in ("VISIT", "PATH"):
            kind = "UNKNOWN"  # "going though C": a conjunction between a verb and its object is a word mistyped
        tokens.append(Token(kind, " ".join(words[i : i + n]), i, i + n))
        i += n
    for k, tok in enumerate(tokens):  # "until you've done both.": "both" with no object after it is a pronoun
        after = tokens[k + 1].kind if k + 1 < len(tokens) else "STOP"
        before = tokens[k - 1].kind if k > 0 else ""
        alone = (before == "AND" and after in ("VISIT", "COMMA")) or (before == "COMMA" and after == "COMMA")
        if tok.kind == "AFTER" and tok.text.lower() == "after" and alone:
            tokens[k] = Token("SEQ", tok.text, tok.start, tok.end)  # "go to B and after to A", "and after, A"
        if (
            tok.kind == "BOTH"
            and k > 0
            and tokens[k - 1].kind in ("FILLER", "VISIT")
            and after in ("STOP", "COMMA", "BREAK")
        ):
            tokens[k] = Token("PRON", tok.text, tok.start, tok.end)
    return tokens


def split_sentences(tokens: list[Token]) -> list[Sentence]:
    """The sentences of ``tokens`` with their phrases (module docstring), those without a group included."""
    out: list[Sentence] = []
    current: list[Token] = []
    for tok in tokens + [Token("STOP", "", -1, -1)]:
        if tok.kind != "STOP":
            current.append(tok)
            continue
        if current:
            out.append(_phrases(current, len(out)))
        current = []
    return out


def _phrases(tokens: list[Token], index: int) -> Sentence:
    phrases: list[Phrase] = []
    between: list[Token] = []
    i = 0
    while i < len(tokens):
        if _starts_group(tokens, i):
            group, i = _group(tokens, i, between)
            if phrases:
                post, between = _split_between(between)
                phrases[-1].post = post
            phrases.append(Phrase(between, group, [], index))
            between = []
        else:
            between.append(tokens[i])
            i += 1
    trailing = between
    if phrases:
        post, trailing = _split_between(between, last=True)
        if not post and trailing and trailing[0].text in (":", "-") and not any(t.kind == "OBJ" for t in trailing):
            post, trailing = trailing, []  # "C: do not visit.": what follows a label's colon is said of it
        phrases[-1].post = post
    return Sentence(phrases, trailing)


def _starts_group(tokens: list[Token], i: int) -> bool:
    kind = tokens[i].kind
    if kind in ("OBJ", "PRON", "REST", "NONE"):
        return not (kind == "PRON" and _subject_pronoun(tokens, i))
    if kind in ("ALL", "ANY"):  # "every object", "any room": a quantifier unless objects follow ("one of A and B")
        at = i + 2 < len(tokens) and tokens[i + 1].text.lower() in _AT and tokens[i + 2].kind == "OBJ"
        return _next_object(tokens, i + 1) is None and not at  # "anything at C": the things at C, so C
    return False


def _subject_pronoun(tokens: list[Token], i: int) -> bool:
    """Whether the pronoun at ``i`` is a clause's subject ("it needs to visit A", "it is closed"): not an object."""
    if tokens[i].text.lower() not in ("it", "they", "this", "that", "these", "those", "there", "which"):
        return False
    if tokens[i].text.lower() == "there":  # "there is ...": a subject only before a copula ("done there head to A"),
        before = tokens[i - 1] if i > 0 else None  # and not behind a noun ("the floor there is wet")
        noun = before is not None and before.kind == "FILLER" and before.text.lower() not in _CLAUSE_OPENERS
        return i + 1 < len(tokens) and tokens[i + 1].kind == "COPULA" and not noun
    before = tokens[i - 1].kind if i > 0 else "BREAK"
    after = tokens[i + 1].kind if i + 1 < len(tokens) else "BREAK"
    if tokens[i].text.lower() == "which":  # a relative pronoun only after a comma: ", which you must not touch"
        return before != "COMMA"
    at_start = before in ("BREAK", "COMMA", "NUM", "SEQ", "AND") or i == 0
    # a verb right after it makes it a subject wherever it stands: "only once it has been to C"
    verb = after in ("COPULA", "VISIT", "PATH") or (
        i + 1 < len(tokens) and tokens[i + 1].text.lower() in _SUBJECT_VERBS
    )
    return verb or (at_start and after not in ("BREAK", "COMMA", "STOP"))


def _next_object(tokens: list[Token], i: int) -> int | None:
    """The index of the object at ``i``, past words like "of the" ("all of A, B"), or None."""
    while i < len(tokens) and tokens[i].kind == "FILLER" and tokens[i].text.lower() in _BEFORE_LIST:
        i += 1
    return i if i < len(tokens) and tokens[i].kind == "OBJ" else None


def _group(tokens: list[Token], i: int, prefix: list[Token]) -> tuple[Group, int]:
    """The group starting at ``tokens[i]``, and the index after it."""
    tok = tokens[i]
    if tok.kind == "PRON":
        return Group((), pronoun=tok, tokens=[tok]), i + 1
    if tok.kind in _QUANTIFIERS:
        return Group((), quantifier=tok.kind, tokens=[tok]), i + 1
    role = next((t.text.lower() for t in reversed(prefix) if t.kind in ("VISIT", "PATH", "NEG", "FIRST", "LAST")), "")
    # "go to A and to B", "stay out of C and also out of D": the verb, or its preposition
    repeats = {" ".join(role.split()[k:]) for k in range(len(role.split()))} if role else set()
    relation = any(t.kind in ("AFTER", "BEFORE", "UNTIL") for t in prefix)
    if relation:  # "before A and before B": the relation word again keeps the group
        repeats.add(next(t.text.lower() for t in reversed(prefix) if t.kind in ("AFTER", "BEFORE", "UNTIL")))
    if any(t.kind == "NEG" for t in prefix):  # "do not go to C and go to A": a verb again is a new clause
        repeats = {r for r in repeats if phrase_at(r.split(), 0, set())[0] == "NEG"}
    objects, joins, used, first = [tok.label], set(), [tok], i
    route_end = i >= 2 and _route_start(tokens, i - 2)
    i += 1
    while i < len(tokens):
        j, seen = i, []
        while j < len(tokens) and (
            tokens[j].kind in _GLUE
            or tokens[j].kind in ("EITHER", "BOTH")
            or tokens[j].text.lower() in repeats
            or (tokens[j].kind in ("FILLER", "SEPARATELY") and tokens[j].text.lower() in _IN_LISTS)
        ):
            seen.append(tokens[j])
            j += 1
        if j >= len(tokens) or tokens[j].kind != "OBJ":
            break
        if seen and not any(t.kind in _GLUE for t in seen):
            break  # "A the B": objects with no list word between are joined only directly ("A B C")
        if any(t.text.lower() in repeats for t in seen) and not any(t.kind in ("AND", "OR", "NOR") for t in seen):
            break  # "visit B, visit C": a verb again after a comma alone starts a clause
        related = j + 1 < len(tokens) and tokens[j + 1].kind in ("AFTER", "BEFORE", "UNTIL")
        if related and (relation or all(t.kind == "COMMA" for t in seen)):  # "A and B, B after A" too
            break  # "A before C and B after C": the object after "and" starts a relation of its own
        if len(objects) == 1 and seen and seen[0].kind == "COMMA" and any(t.kind in ("AND", "OR") for t in seen):
            break  # "after A, and C after B": a comma and a conjunction after one object start a clause
        if role and all(t.kind == "COMMA" for t in seen) and j + 1 < len(tokens) and tokens[j + 1].kind == "COPULA":
            break  # "Go to A, C is off limits": the object after the comma is the subject of a clause of its own
        if route_end and _route_start(tokens, j):
            break  # "A to C or B to C": the list word joins two routes, not two objects
        joins.update(t.kind for t in seen if t.kind in _GLUE)
        objects.append(tokens[j].label)
        used += seen + [tokens[j]]
        i = j + 1
    if relation and joins == {"COMMA"}:  # "After B, A.": no list word, so the comma ends the relation's object
        return Group(tuple(objects[:1]), frozenset(), tokens=used[:1]), first + 1
    return Group(tuple(objects), frozenset(joins), tokens=used), i


def _route_start(tokens: list[Token], i: int) -> bool:
    """Whether the object at ``i`` starts a route to another object: "B to C", "B into C"."""
    return (
        i + 2 < len(tokens)
        and tokens[i].kind == "OBJ"
        and tokens[i + 1].kind == "VISIT"
        and tokens[i + 1].text.lower() in ("to", "into")
        and tokens[i + 2].kind == "OBJ"
    )


def _introduction(tokens: list[Token], role: int) -> int:
    """Where the words introducing a group start, given its last role word: with a relation word before that role
    word, and "only" or "not" before the relation ("only once you have visited A")."""
    start = j = role
    while j > 0 and tokens[j - 1].kind == "FILLER":
        j -= 1
    if j > 0 and tokens[j - 1].kind in ("AFTER", "BEFORE", "UNTIL", "BETWEEN"):
        start = j - 1
        if start > 0 and (tokens[start - 1].kind == "ONLY" or tokens[start - 1].text.lower() in ("not", "never")):
            start -= 1
    return start


def _split_between(tokens: list[Token], last: bool = False) -> tuple[list[Token], list[Token]]:
    """The words between two groups: those about the group before (post), and the rest (the next prefix)."""
    cut, copula = 0, False
    if not last:  # the words after the last conjunction or break introduce the next group ("a room that isn't D")
        joints = [i for i, t in enumerate(tokens) if t.kind in ("COMMA", "BREAK", "SEQ", "AND", "OR", "NUM", "ORDINAL")]
        roles = [i for i, t in enumerate(tokens) if t.kind in _ROLES]
        if joints:
            tokens_about = tokens[: joints[-1]]
        elif roles:  # no joint: the last role word introduces the next group ("a room that isn't D", "C is never
            tokens_about = tokens[: _introduction(tokens, roles[-1])]  # visited while you travel to A")
        else:  # only the order words right behind the group are about it
            n = next((i for i, t in enumerate(tokens) if t.kind not in _ADJACENT), len(tokens))
            tokens_about = tokens[:n]
    else:
        tokens_about = tokens
    while cut < len(tokens_about):
        kind = tokens[cut].kind
        if kind == "ONLY" and cut + 1 < len(tokens) and tokens[cut + 1].kind in ("AFTER", "BEFORE", "UNTIL"):
            break  # "Visit B only after A": the "only" is the relation's
        copula = copula or kind == "COPULA" or (kind == "NEG" and tokens[cut].text.lower().split()[0] in _COPULAS)
        if kind == "NEG" and cut + 1 < len(tokens_about) and tokens[cut + 1].kind == "COPULA":
            copula = True  # "C never gets visited": the negation before the copula is about C too
        if (
            kind in _POST
            or (copula and kind not in _JOINTS)
            or (kind == "NEG" and tokens[cut].text.lower() in _PREDICATES)
        ):
            cut += 1
        elif kind in _DANGLING and (
            (last and all(t.kind in _POST for t in tokens[cut + 1 :]))
            or (cut == len(tokens_about) - 1 and len(tokens_about) < len(tokens) and tokens[cut + 1].kind == "COMMA")
        ):
            cut += 1  # "C comes after.", "go C after, never go A": about C, with nothing after it in its clause
        else:
            break
    return tokens[:cut], tokens[cut:]
