"""What a phrase says (the reader's rule 1): its polarity, its relation word, its place words and modifiers.

Each phrase (:mod:`crux_mj.language.clauses`) is read by the same rules:

* **Polarity.** The negations in front of a group since the last break or conjunction are counted,
  with those behind it after a copula ("A is off limits", "Touching A is prohibited") or said of
  it ("give A a wide berth", "leave C alone"). "Not" and its kind count once however often said;
  each negative word counts ("avoid", "skip", "miss", "without"): an odd count forbids the group
  ("never go to C", "keep clear of C"), an even one visits it ("don't miss B", "never forget to
  touch C"). A negation before a comma carries over it only when nothing but emphasis stands with
  it ("Never, ever visit B"). "Hold off on / wait to X until Y" postpones X; "if you like" makes a
  group optional; "is fine to touch" permits without asking.
* **Relation words** (after, before, until, once, having, prior to, between ...) make the group a
  target to be ordered against the step it qualifies (:mod:`crux_mj.language.relations`);
  "only", "not" before them make them strict ("only after B", "not before B").
* **Modifiers** ("in any order", "or both", "but not both", "any single one will do", "the order is
  up to you") are about the group before them, or the one after when none is before.
* **Pronouns** ("it", "there", "them", "doing so") stand for the group named before, skipping a
  forbidden one for a visit and the steps of parallel relations ("C before it, B after it"); a
  pronoun before a colon points at the list after it ("Never visit these: A and B"), and a label
  before a colon takes what is said of it ("A: avoid it").
* **Quantifier exceptions**: "every object except C" forbids C, "avoid all but C" allows it,
  "nothing except C" asks for C and no other object.

Two safety nets keep a word from silently becoming a visit: a word the reader does not know, in
the clause of an object, is refused with its name; so is a negation word that no rule counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from typing import TYPE_CHECKING

from ..errors import InstructionError
from .clauses import RESETS, Group, Phrase, Sentence, split_sentences, tokenize
from .lexicon import Token

if TYPE_CHECKING:
    from .relations import Node

#: Fillers that may stand with a negation before a comma and let it carry over ("Never, ever ...").
_EMPHASIS = frozenset(
    (
        "ever", "at all", "under any circumstances", "whatever happens", "no matter what", "at any time",
        "please", "but", "and", "so", "whatsoever", "really", "absolutely", "and please", "again",
    )
)  # fmt: skip


#: Negations that, right after a quantifier, name its exception ("every object except C").
_EXCEPT = frozenset(
    (
        "except",
        "excepting",
        "excluding",
        "other than",
        "but not",
        "rather than",
        "but",
        "apart from",
        "aside from",
        "save for",
    )
)


#: Relation words that also keep the step away until their object ("only if you have been to A").
_STRICT = frozenset(
    ("only if", "if and only if", "but only if", "only when", "no earlier than", "not earlier than", "no sooner than")
)


#: Pronouns that, before a colon, point at the list after it.
_POINTING_AHEAD = frozenset(
    ("these", "those", "the following", "any of these", "any of the following", "all of these", "all of the following",
     "each of these", "these objects", "the following objects", "one of these", "either of these", "both of these")
)  # fmt: skip


#: Relation words of condition rather than time: they order visits, but put no time limit on an avoidance.
CONDITIONS = frozenset(
    ("provided", "provided that", "as long as", "only if", "if and only if", "but only if", "when", "whenever",
     "on the condition that", "on condition that", "unless")
)  # fmt: skip
#: Words that state what there is, not what to do.
_THERE_ARE = frozenset(("there is", "there are", "there's", "here is", "here are", "here's"))
#: Words that give a reason or a consequence: what follows them in their clause is no task.
_REASONS = frozenset(("because", "since", "cause", "otherwise", "given that", "seeing that"))
#: Words of permission: with "only" behind the group, they allow it and forbid the rest.
_PERMISSIONS = frozenset(("allowed", "permitted", "may", "can"))
#: Negations that describe an object as bad rather than deny: they never cancel another negation.
_DESCRIBING = frozenset(
    ("hazard", "hazards", "a hazard", "danger", "a danger", "trap", "a trap", "lava", "dangerous", "hazardous",
     "unsafe", "closed", "blocked", "broken", "restricted", "toxic", "repaired", "under repair", "out of order",
     "off limits", "forbidden", "prohibited", "banned", "taboo", "out of bounds", "no go", "off the table",
     "out of the question", "untouched", "unvisited", "slippery", "wet", "flooded", "icy", "muddy", "on fire",
     "fragile", "occupied", "locked", "spill", "a spill", "being repaired")
)  # fmt: skip
#: Negations that only say "not": said twice, they still say "not" (the negative words are counted each).
_PARTICLES = frozenset(
    ("not", "no", "never", "never once", "not once", "never ever", "don't", "dont", "do not", "does not", "doesn't",
     "doesnt", "did not", "didn't", "isn't", "isnt", "aren't", "arent", "is not", "are not", "must not", "mustn't", "mustnt", "should not", "shouldn't",
     "shouldnt", "may not", "cannot", "can't", "cant", "can not", "won't", "wont", "will not", "wouldn't", "wouldnt",
     "couldn't", "couldnt", "under no circumstances", "under no condition", "under no conditions", "on no account",
     "by no means", "in no way", "at no point", "at no time", "in no case", "neither", "nor")
)  # fmt: skip


#: Words that say a group is told what the group before it was ("C too").
_ALSO = frozenset(("too", "as well", "also", "and also", "likewise", "either"))
_LEAVE = frozenset(("leave", "let", "leaving", "left"))


_MODIFIERS = frozenset(("ANY_ORDER", "IN_ORDER", "OR_BOTH", "NOT_BOTH", "ANY", "SEPARATELY"))


_ORDER_WORDS = (
    "any", "whatever", "whichever", "either", "no ", "not", "matter", "irrelevant", "pick", "choose", "choice",
    "up to you", "free", "flexible", "random", "like", "please", "want", "call", "discretion", "preference",
)  # fmt: skip


@dataclass(eq=False)
class Said:
    """What one phrase says, before relations are resolved (fields filled by :mod:`~crux_mj.language.relations`
    are marked)."""

    phrase: Phrase
    polarity: str  # visit, avoid, postpone, optional, mention
    role: str  # goal, path, bare
    relation: str | None  # after, before, until
    strict: bool
    first: bool
    last: bool
    seq: bool  # an explicit sequence word in front of it
    alt: bool  # a clause-level "or" in front of it
    separately: bool
    pre: bool  # "before that" about it
    clause_start: bool  # a break or a comma in front of it (or the sentence's start)
    own: list[Token]
    word: str  # the relation word, if any
    negations: list[Token]  # the negation words this phrase counted (rule 1)
    modifiers: list[Token]
    back_modifiers: list[Token]
    exception: bool = False  # "except X" right after a quantifier
    ref: Said | None = None  # a pronoun's group
    node: Node | None = None
    avoid_others: bool = False
    dropped: bool = False
    topic: bool = False  # a label said before what is said of it ("A: avoid it")
    anchors: list[Said] = field(default_factory=list)
    front: bool = False
    new: bool = True
    other: Node | None = None  # the second object of "between A and B"


def read_phrases(instruction: str, labels: tuple[str, ...]) -> tuple[list[Token], list[list[Said]]]:
    """The tokens of ``instruction`` and what each phrase of each sentence says (module docstring).

    Raises:
        InstructionError: For an object not in the arena, a word the reader does not know next to an
            object, or a negation no rule can attach to an object.
    """
    tokens = _order_words(tokenize(instruction, labels))
    sentences = split_sentences(tokens)
    said = [[_analyse(p, i, sentence) for i, p in enumerate(sentence.phrases)] for sentence in sentences]
    vetted = [t for sentence, ss in zip(sentences, said) for t in _left_over_negation(sentence, ss)]
    _reasons(said)
    _apply_modifiers(sentences, said)
    everything = [s for ss in said for s in ss]
    _resolve_pronouns(everything)
    _ellipses(everything)
    _manner(said)
    _appositions(said)
    _exceptions(said)
    _check_unknown(everything)
    _check_negations_used(tokens, said, vetted)
    return tokens, said


# ---- rule 1: what a phrase says ---------------------------------------------------------------------
def _order_words(tokens: list[Token]) -> list[Token]:
    """A clause without objects that speaks of the order ("the order is up to you") lets it be any, or keeps it."""
    out = list(tokens)
    start = 0
    for end in range(len(out) + 1):
        if end < len(out) and out[end].kind not in ("COMMA", "BREAK", "STOP", "NUM", "SEQ"):
            continue
        run = out[start:end]
        words = {t.text.lower() for t in run}
        text = " " + " ".join(t.text.lower() for t in run) + " "
        if run and {"order", "sequence"} & words and not any(t.kind in ("ANY_ORDER", "IN_ORDER", "OBJ") for t in run):
            cues = [w for w in _ORDER_WORDS if w in text]
            negated = any(t.kind == "NEG" for t in run)
            permissive = negated or bool(cues) and cues != ["matter"]  # "this order matters": it is kept
            kind = "ANY_ORDER" if permissive else "IN_ORDER"
            i = next(i for i in range(start, end) if out[i].text.lower() in ("order", "sequence"))
            out[i] = Token(kind, out[i].text, out[i].start, out[i].end)
            for j in range(start, end):  # "order not important": its negation is about the order
                if out[j].kind == "NEG":
                    out[j] = Token("FILLER", out[j].text, out[j].start, out[j].end)
        start = end + 1
    return out


def _analyse(phrase: Phrase, index: int, sentence: Sentence) -> Said:
    prefix = phrase.prefix
    reset = max((i for i, t in enumerate(prefix) if t.kind in RESETS), default=-1)
    seq = any(t.kind in ("SEQ", "ORDINAL", "NUM") for t in prefix)
    alt = any(t.kind == "OR" for t in prefix[reset + 1 :])
    # a conjunction starts the phrase's own clause too: "give A a wide berth and go to C" (no negation crosses it)
    reset = max((i for i, t in enumerate(prefix) if t.kind in RESETS or t.kind in ("AND", "OR")), default=-1)
    active = prefix[reset + 1 :]
    parts: list[list[Token]] = [[]]
    for t in active:
        if t.kind == "COMMA":
            parts.append([])
        else:
            parts[-1].append(t)
    own = parts[-1]
    carried: list[Token] = []
    for part in parts[:-1]:
        kinds = {t.kind for t in part}
        if "UNKNOWN" in kinds or "VISIT" in kinds or "PATH" in kinds:
            continue
        emphatic = all(t.kind in ("NEG", "AND") or t.text.lower() in _EMPHASIS for t in part)
        carried += [t for t in part if t.kind in ("FIRST", "LAST", "ORDINAL", "PRE", "ONLY", "POSTPONE", "OPTIONAL")]
        if all(t.kind in ("AFTER", "BEFORE", "UNTIL", "ONLY", "AND") for t in part):
            carried += [t for t in part if t.kind in ("AFTER", "BEFORE", "UNTIL")]  # "after, and only after, B"
        carried += [t for t in part if t.kind == "NEG" and emphatic]
    heading = prefix[: reset + 1]
    labels_only = all(
        t.kind in ("FIRST", "LAST", "ORDINAL", "FILLER", "BREAK", "NEG") or t.text.lower() == "to" for t in heading
    )
    if index == 0 and heading and heading[-1].kind == "BREAK" and labels_only:  # "First: go to D.": a label
        carried += [t for t in heading if t.kind in ("FIRST", "LAST", "NEG")]  # "Don't: C."
    markers = carried + own
    dropped = [t for t in prefix if t.kind in ("NEG", "POSTPONE") and t not in markers]
    # "Avoid C, since the floor there is wet, and go to A": a reason without an object says again what is bad
    said_before = sentence.phrases[index - 1].post if index > 0 else []
    restated = [
        t for t in dropped
        if t.text.lower() in _DESCRIBING
        and any(u.text.lower() in _REASONS for u in said_before + prefix[: prefix.index(t)])
    ]  # fmt: skip
    dropped = [t for t in dropped if t not in restated]
    if dropped and not any(t.kind in ("NEG", "POSTPONE") for t in markers):
        # "Never - ever - go to C": a negation cut off from the object by a break must not leave it a visit
        raise InstructionError(
            f"the reader cannot tell whether {dropped[-1].text!r} is about {group_names(phrase.group)}; "
            f"say it next to the object, e.g. 'never touch {group_names(phrase.group)}' or 'visit {group_names(phrase.group)}'"
        )
    # relations: the last relation word in the phrase's own clause; "only" / "not" before it make it strict
    relation, strict, flipped, word = None, False, -1, ""
    related = [t for t in carried if t.kind in ("AFTER", "BEFORE", "UNTIL", "ONLY")] + own
    for i, t in enumerate(related):
        if t.kind in ("AFTER", "BEFORE", "UNTIL", "BETWEEN"):
            relation, word = t.kind.lower(), t.text
            strict = strict or any(u.kind == "ONLY" for u in related[:i]) or t.text.lower() in _STRICT
            if i > 0 and related[i - 1].text.lower() in ("not", "never", "but not", "and not"):
                # "not before B" is "only after B"; "not after B" is "before B"
                flipped = markers.index(related[i - 1])
                relation = {"before": "after", "until": "after", "after": "before", "between": "between"}[relation]
                strict = relation == "after"
    counted = [t for i, t in enumerate(markers) if t.kind in ("NEG", "NEITHER") and i != flipped]
    counted += [t for t in _behind_copula(phrase.post) if t.kind == "NEG"]
    # "not" and its kind count once however often they are said ("Don't, under no circumstances, visit A");
    # a negative word after one cancels it ("don't miss B", "never forget C", "can't finish without B")
    # a word that says the object is bad ("the hazard at C", "the forbidden C") cancels no "avoid": it counts
    # only alone, and once
    describing = [t for t in counted if t.text.lower() in _DESCRIBING]
    scored = [t for t in counted if t not in describing] or describing[:1]
    particles = [t for t in scored if t.kind == "NEITHER" or t.text.lower() in _PARTICLES]
    negations = min(len(particles), 1) + len(scored) - len(particles)
    if any(t.text.lower() == "alone" for t in phrase.post) and any(t.text.lower() in _LEAVE for t in markers):
        negations += 1  # "leave C alone"; but "visit A alone" is no prohibition
    if relation is not None and word.lower() in CONDITIONS and any(t.kind == "SEPARATELY" for t in own + phrase.post):
        relation = None  # "Go to B, as long as you also visit A at some point": a visit, in no order
    if relation is not None and negations % 2 and (word.lower().split()[0] == "having" or word.lower() in CONDITIONS):
        relation = None  # "having avoided A all along", "provided you never touch C": the avoidance holds throughout
    if relation is not None and negations % 2:  # "never ... after B": what is forbidden, the order or the object?
        words = " ".join(t.text for t in own + phrase.group.tokens)
        raise InstructionError(
            f"in '{words}' the reader cannot tell what the negation forbids; say the order and what to avoid apart, "
            "e.g. 'visit A after B' and 'never touch C'"
        )
    kinds = {t.kind for t in markers} | {t.kind for t in phrase.post}
    fine = any(t.kind == "OPTIONAL" and t.text.lower().split()[0] in ("is", "are") for t in phrase.post)
    choosing = "OR" in phrase.group.joins or any(t.kind in ("ANY", "EITHER") for t in prefix)
    if phrase.group.quantifier == "NONE":
        polarity = "visit"  # "nothing else", "nowhere else": read by the quantifier rule
    elif "POSTPONE" in kinds and negations % 2 == 0:
        polarity = "postpone"
    elif negations % 2:
        polarity = "avoid"
    elif choosing and fine:
        polarity = "visit"  # "Either of B or D is acceptable": the choice is the task
    elif "OPTIONAL" in kinds or ("PERMIT" in kinds and not negations and "NEG" not in kinds):
        polarity = "optional"  # "if you like", "is fine to touch"; but "is not allowed to skip C" asks for C
    else:
        polarity = "visit"
    # "A is the only other object you may touch": behind a copula, "only" makes the group the only one allowed
    only_behind = bool(phrase.post) and phrase.post[0].kind == "COPULA" and any(t.kind == "ONLY" for t in phrase.post)
    # "You're allowed at B and C only": a permission with "only" behind the group, the same
    permitted = any(t.text.lower() in _PERMISSIONS for t in own) and phrase.post[:1] and phrase.post[0].kind == "ONLY"
    only_behind = only_behind or bool(permitted)
    if only_behind and polarity in ("optional", "visit") and (permitted or polarity == "optional"):
        polarity = "allowed"
    roles = [t for t in markers + _behind_copula(phrase.post) if t.kind in ("VISIT", "PATH", "FIRST", "LAST")]
    role = "bare" if not roles else ("path" if roles[-1].kind == "PATH" else "goal")
    if phrase.group.quantifier in ("ALL", "REST") and role == "bare" and polarity == "visit":
        polarity = "mention"  # "Everything except C is fine": a statement, not a task
    if role == "bare" and polarity == "visit" and any(t.text.lower() in _THERE_ARE for t in active):
        polarity = "mention"  # "There are four objects here, A, B, C and D": a statement
    in_relation = relation is not None
    first = not in_relation and any(t.kind == "FIRST" for t in markers + phrase.post)
    last = not in_relation and any(t.kind == "LAST" for t in markers + phrase.post)
    if first and last:  # "first ... last" in one phrase: the later word wins
        position = [t for t in markers + phrase.post if t.kind in ("FIRST", "LAST")][-1].kind
        first, last = position == "FIRST", position == "LAST"
    and_also = reset >= 0 and prefix[reset].text.lower() == "and also"  # "and also by D": a step of its own
    pre = any(t.kind == "PRE" for t in markers + phrase.post)  # "before that": "sometime before that" is no "also"
    split = max((i for i, t in enumerate(prefix) if t.kind in RESETS | {"COMMA"}), default=-1)
    back = [t for t in prefix[: split + 1] if t.kind in _MODIFIERS and t.kind != "SEPARATELY"]
    mods = [t for t in prefix[split + 1 :] + phrase.post if t.kind in _MODIFIERS and t.kind != "SEPARATELY"]
    if index == 0:  # nothing before it in the sentence: "NO PARTICULAR ORDER: C, A, D." is about what follows
        mods, back = back + mods, []
    return Said(
        phrase=phrase,
        polarity=polarity,
        role=role,
        relation=relation,
        strict=strict,
        first=first,
        last=last,
        seq=seq,
        alt=alt,
        separately=(any(t.kind == "SEPARATELY" for t in markers + phrase.post) or and_also)
        and relation is None
        and not pre,
        pre=pre,
        clause_start=index == 0 or split >= 0,
        own=own,
        word=word,
        negations=counted
        + [t for t in markers if t.kind == "POSTPONE"]
        + ([markers[flipped]] if flipped >= 0 else [])
        + restated,
        modifiers=mods,
        back_modifiers=back,
        avoid_others=relation is None
        and (
            (polarity == "visit" and _restricted(own, sentence.phrases[index + 1 :]) and role != "path")
            or (polarity == "visit" and _only_behind_alone(phrase, sentence, index))
            or (only_behind and polarity in ("visit", "allowed"))
        ),
    )


def _only_behind_alone(phrase: Phrase, sentence: Sentence, index: int) -> bool:
    """Whether "only" ends the sentence right behind a group named again ("Go to A, and A only."): every other
    object is forbidden."""
    last = index == len(sentence.phrases) - 1 and not sentence.trailing
    again = any(set(phrase.group.objects) <= set(p.group.objects) for p in sentence.phrases[:index])
    return last and again and bool(phrase.post) and phrase.post[0].kind == "ONLY"


def _restricted(own: list[Token], after: list[Phrase]) -> bool:
    """Whether "only" stands right before the group or its role word ("only touch A", "touch only B"):
    the objects named are the only ones to touch, so every other is forbidden. Before a relation that follows
    ("only go to C after A", "only go to D by entering B") it is the relation's or the way's; on a way ("go only
    through A or B to C") it says the way must be one of them (as GLTL's commands use it), so it forbids nothing
    there (the caller leaves ways out)."""
    following = next(iter(after), None)
    joined = following is not None and not any(t.kind in ("COMMA", "BREAK", "AND", "OR") for t in following.prefix)
    if joined and any(t.kind in ("AFTER", "BEFORE", "UNTIL", "PATH") for t in following.prefix):
        return False  # "only go to D by first entering B": the way's; but not "touch only A, but not before B"
    close = [t for t in own if not (t.kind == "FILLER" and t.text.lower() in ("the", "a", "an"))][-2:]
    if any(t.kind == "ONLY" for t in close) or (any(t.kind == "ONLY" for t in own) and own[-1].kind == "COPULA"):
        return True  # "only touch A", "the only object the robot may enter is B"
    if any(t.kind == "ONLY" for t in own):  # "The only objects you may pass on your way to A are B and D"
        raise InstructionError(
            "the reader cannot tell which objects 'only' restricts here; say it next to them, "
            "e.g. 'touch only B and D on your way to A'"
        )
    return False


def _reasons(said: list[list[Said]]) -> None:
    """ "Visit C, then A, because the parcel at C goes to A": a reason's visits are no tasks (its prohibitions are),
    up to the next conjunction, sequence word or break."""
    for sentence_said in said:
        giving = False
        for s in sentence_said:
            kinds = [t.kind for t in s.phrase.prefix]
            joint = max((i for i, k in enumerate(kinds) if k in ("AND", "OR", "SEQ", "BREAK", "NUM")), default=-1)
            verbs = [next((k for k in kinds[i + 1 :] if k != "FILLER"), "") for i in range(len(kinds))]
            ordered = [i for i, k in enumerate(kinds) if k == "COMMA" and verbs[i] in ("VISIT", "PATH", "NEG")]
            joint = max([joint] + ordered)  # "Because the camera at C needs checking, visit C": the order after
            because = [i for i, t in enumerate(s.phrase.prefix) if t.text.lower() in _REASONS]
            giving = bool(because) and because[-1] > joint or (giving and joint < 0)
            if giving and s.polarity == "visit" and s.relation is None:
                s.polarity = "mention"


def _left_over_negation(sentence: Sentence, said: list[Said]) -> list[Token]:
    """A negation at a sentence's end that no group took ("Visit B, and never.") is refused, not dropped; but "Keep
    out of C, it is closed today" says again of a forbidden object that it is forbidden."""
    left = [t for t in sentence.trailing if t.kind in ("NEG", "POSTPONE")]
    if not left:
        return []
    subject = next((t for t in sentence.trailing if t.kind not in ("COMMA", "BREAK", "FILLER")), None)
    if said and said[-1].polarity == "avoid" and subject is not None and subject.kind == "PRON":
        return left
    if said and said[-1].polarity == "avoid" and all(t.text.lower() in _DESCRIBING for t in left):
        return left  # "Skip C because it's wet", "keep away from A, it's slippery": said again of C
    first, rest = sentence.trailing[0], sentence.trailing[1:]
    plain = said and said[-1].role == "bare" and said[-1].relation is None and said[-1].polarity == "visit"
    if plain and first.text.lower() in ("not", "never") and all(t.kind == "FILLER" for t in rest):
        said[-1].polarity = "avoid"  # "... and C not at all.": the negation right behind its object
        said[-1].negations = said[-1].negations + [first]
        return left
    about = f"; say it next to the object, e.g. 'never touch {group_names(said[-1].phrase.group)}'" if said else ""
    raise InstructionError(f"the reader cannot tell what {left[0].text!r} forbids in this sentence{about}")


def _behind_copula(post: list[Token]) -> list[Token]:
    for i, t in enumerate(post):
        if t.kind == "COPULA":
            return post[i + 1 :]
        if t.kind == "NEG":  # a negation that is its own copula: "is not", "must not"
            return post[i:]
    return []


# ---- order modifiers, pronouns, appositions, exceptions ------------------------------------------------------
def _apply_modifiers(sentences: list[Sentence], said: list[list[Said]]) -> None:
    """Attach "in any order", "or both", "any single one will do" ... to the group they are about: the one before
    them in their sentence, or the last one of the sentence before ("Go to A. Also go to C. Any order works.")."""
    last: Said | None = None
    for sentence, sentence_said in zip(sentences, said):
        for k, s in enumerate(sentence_said):
            if s.back_modifiers and k > 0:
                sentence_said[k - 1].modifiers += s.back_modifiers
            s.back_modifiers = []
        trailing = [t for t in sentence.trailing if t.kind in _MODIFIERS]
        holder = sentence_said[-1] if sentence_said else last
        if holder is not None:
            holder.modifiers += trailing
        if sentence_said:
            last = sentence_said[-1]


def _resolve_pronouns(everything: list[Said]) -> None:
    """Each pronoun stands for the group named before it. A relation behind a step is not about that step
    ("C before it": "it" is not C), nor about another such step ("C before it, B after it")."""
    for k, s in enumerate(everything):
        if s.phrase.group.pronoun is None:
            continue
        for j in range(k - 1, -1, -1):
            candidate = everything[j]
            nxt = everything[j + 1]
            satellite = nxt.phrase.group.pronoun is not None and nxt.relation is not None and not nxt.clause_start
            if satellite or (candidate.polarity == "avoid" and s.polarity == "visit" and s.relation is None):
                continue  # "go to B but do not use D to get there": where to go is not what to avoid
            if s.phrase.group.pronoun.text.lower() == "both" and len(candidate.phrase.group.objects) < 2:
                continue  # "stay out of B until you've done both": both of a pair
            if candidate.phrase.group.pronoun is None:
                s.ref = candidate
                break
            if candidate.ref is not None:
                s.ref = candidate.ref
                break
        ahead = everything[k + 1] if k + 1 < len(everything) else None
        points_ahead = (
            ahead is not None
            and ahead.phrase.sentence == s.phrase.sentence
            and ahead.phrase.prefix[:1]
            and (ahead.phrase.prefix[0].text in (":", "-") or ahead.phrase.prefix[-1].text == ":")
            and not ahead.negations
            and ahead.role == "bare"
            and ahead.relation is None
        )
        if points_ahead and (s.ref is None or s.phrase.group.pronoun.text.lower() in _POINTING_AHEAD):
            # "Never visit these: A and B.": what the pronoun is told applies to the list after it
            ahead.polarity, ahead.role, ahead.first, ahead.last = s.polarity, s.role, s.first, s.last
            said_of = s.own + s.modifiers + ahead.back_modifiers  # "Visit these, in this order: C, B."
            ahead.modifiers += [t for t in said_of if t.kind in ("ANY", "IN_ORDER", "ANY_ORDER")]
            if s.phrase.group.pronoun.text.lower().split()[0] in ("any", "one", "either"):
                ahead.modifiers.append(Token("ANY", s.phrase.group.pronoun.text, -1, -1))
            ahead.negations = ahead.negations + s.negations
            s.ref, s.dropped = None, True
        elif s.ref is None:  # "Do these in order: ...": a pronoun that points ahead names nothing here
            s.dropped = True


def _ellipses(everything: list[Said]) -> None:
    """ "A is off limits, C too": a bare group with "too" / "as well" / "also" is told what the one before was."""
    for previous, s in pairwise(everything):
        words = {t.text.lower() for t in s.own + s.phrase.post + s.phrase.prefix[-1:]}  # "..., and also D"
        so_is = len(s.own) >= 2 and s.own[-2].text.lower() in ("so", "as", "and so") and s.own[-1].kind == "COPULA"
        bare = s.role == "bare" and s.relation is None and not s.negations and (words & _ALSO or so_is)
        if bare and previous.polarity in ("avoid", "optional") and previous.relation is None:
            s.polarity = previous.polarity
        # "Keep away from D, and also from C": the preposition of the negation again, without a verb
        said_again = [t for t in s.own if t.kind in ("VISIT", "PATH")]
        negated = [t.text.lower() for t in previous.negations if t.kind == "NEG"]
        again = all(any(n.endswith(" " + t.text.lower()) for n in negated) for t in said_again)
        unsaid = not s.negations and s.relation is None
        if said_again and again and unsaid and previous.polarity == "avoid" and s.polarity == "visit":
            s.polarity = "avoid"


def _manner(said: list[list[Said]]) -> None:
    """ "Do not enter D through C": a negated goal with its waypoint forbids the way, not the goal."""
    for sentence_said in said:
        for a, b in pairwise(sentence_said):
            joined = not any(t.kind in ("COMMA", "BREAK", "SEQ", "AND", "OR", "NUM", "NEG") for t in b.phrase.prefix)
            negated_goal = a.polarity == "avoid" and a.role == "goal" and a.relation is None and a.ref is None
            if negated_goal and joined and b.role == "path" and b.polarity == "visit" and b.relation is None:
                a.polarity, b.polarity = "visit", "avoid"


def _appositions(said: list[list[Said]]) -> None:
    """ "every object - A, B, C and D -", "one of the following: A, D": the list is the quantifier's."""
    for sentence_said in said:
        for a, b in pairwise(sentence_said):
            q = a.phrase.group.quantifier
            if q in ("ALL", "ANY") and not a.phrase.group.objects and b.role == "bare" and b.relation is None:
                prefix = b.phrase.prefix
                if any(t.kind not in ("BREAK", "COMMA", "FILLER") for t in prefix) or not any(
                    t.kind in ("BREAK", "COMMA") for t in prefix
                ):
                    continue  # an apposition is set off by a dash, a colon or a comma
                b.polarity, b.role, b.first, b.last = a.polarity, a.role, a.first, a.last
                b.modifiers = a.modifiers + b.modifiers + [Token(q, a.phrase.group.tokens[0].text, -1, -1)]
                a.dropped = True


def _exceptions(said: list[list[Said]]) -> None:
    """ "nothing except C": C is visited and no other object; "every object except C": C is not."""
    for sentence_said in said:
        for a, b in pairwise(sentence_said):
            quantifier = a.phrase.group.tokens[0].text.lower().split() if a.phrase.group.quantifier else []
            said_after = bool(b.own) and b.own[0].text.lower() in _EXCEPT
            said_in = bool(quantifier) and not b.own and quantifier[-1] in _EXCEPT  # "nothing but A"
            fronted = bool(a.own) and a.own[0].text.lower() in _EXCEPT and bool(b.phrase.group.quantifier)
            if fronted and not a.phrase.group.quantifier:  # "Except for C, don't visit anything": the same, said first
                a, b = b, a
            elif not a.phrase.group.quantifier or not (said_after or said_in):
                continue
            b.exception = True
            if a.phrase.group.quantifier == "NONE" and _participle(a) and a is not sentence_said[0]:
                b.polarity = "allowed"  # "Travel to B, touching nothing except A": a manner of the way, A may be
                a.avoid_others = True  # touched, not must
            elif a.phrase.group.quantifier == "NONE":
                b.polarity = "visit"
                a.avoid_others = True
            elif a.polarity == "avoid":  # "avoid all but C": C is allowed, the others are not
                b.polarity = "allowed"
                a.avoid_others = True
            else:  # "visit all objects but B": B is not visited, nor touched
                b.polarity = "avoid"
                if a.polarity == "mention" and any(t.kind == "VISIT" for t in _behind_copula(b.phrase.post)):
                    a.polarity = "visit"  # "Everything except A and D should be visited": the subject is visited


def _participle(s: Said) -> bool:
    """Whether the phrase's verb is a participle ("touching nothing", "passing nothing but A")."""
    return any(t.kind in ("VISIT", "PATH") and t.text.lower().split()[0].endswith("ing") for t in s.own)


def _check_negations_used(tokens: list[Token], said: list[list[Said]], vetted: list[Token]) -> None:
    """The safety net of rule 1: every negation word must have been counted for some group; one that no rule
    used would otherwise be dropped, and its object read as a visit."""
    used = {(t.start, t.end) for ss in said for s in ss if not s.dropped for t in s.negations}
    used |= {(t.start, t.end) for t in vetted}
    for t in tokens:
        if t.kind in ("NEG", "POSTPONE", "NEITHER") and (t.start, t.end) not in used:
            raise InstructionError(
                f"the reader cannot tell which object {t.text!r} is about; say it next to the object, "
                "e.g. 'never touch C'"
            )


def _check_unknown(everything: list[Said]) -> None:
    """A word the reader does not know, in the clause of an object it could decide, is refused."""
    for s in everything:
        if s.dropped or s.polarity == "optional":
            continue
        unknown = [t for t in s.own + s.phrase.post if t.kind == "UNKNOWN"]
        if unknown:
            names = group_names(s.phrase.group)
            raise InstructionError(
                f"the reader does not know the word {unknown[0].text!r} next to {names}, so it cannot tell whether "
                f"to visit or to avoid it; say it with known words, e.g. 'visit {names}' or 'never touch {names}'"
            )


def group_names(group: Group) -> str:
    if group.objects:
        return " and ".join(group.objects)
    return (group.pronoun or group.tokens[0]).text
