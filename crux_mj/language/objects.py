"""Which words of an instruction name objects: one detector for the baseline's parse and for the reader.

An object is named by a word of one letter. The rules, per sentence:

* **Letter case.** If the sentence writes some object in capitals, only capitals name objects
  there ("Take a look at C.": the small "a" is a word). If it writes none in capitals, small
  letters name objects ("go to a then b" is A, then B).
* **The article and the pronoun.** "a" (and a capital "A" that starts a sentence) is the article
  when the next word is one a noun phrase goes on with ("a look", "A visit to B", "a good
  plan"); it is an object when the next word is punctuation, the end, another object, or a word
  that goes with objects (and, or, then, first, before, is ...: "go to a then b", "A is off
  limits"). "I" is the pronoun when a word other than those follows it ("I want you to ...").
* **List labels.** A small letter or a roman numeral before a closing bracket numbers an item
  ("a) B b) C", "(ii)"); it names nothing.

A letter that names an object not in the arena is refused, with its name.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import InstructionError
from .lexicon import PUNCTUATION, is_enumerator, phrase_at

#: Kinds of the next word after which "a" / "I" is an object: words that go with objects, not in a noun phrase.
_GOES_WITH_OBJECTS = frozenset(
    (
        "AND", "OR", "NOR", "SEQ", "FIRST", "LAST", "ORDINAL", "AFTER", "BEFORE", "UNTIL", "PRE", "ONLY",
        "ANY_ORDER", "IN_ORDER", "OR_BOTH", "NOT_BOTH", "OPTIONAL", "SEPARATELY", "COPULA",
    )
)  # fmt: skip
#: The first words of negations that deny a verb ("A must not", "A is never"), not describe a noun ("A dangerous").
_VERBAL = frozenset(
    ("not", "never", "must", "mustn't", "cannot", "can't", "can", "should", "shouldn't", "is", "isn't", "are", "aren't",
     "will", "won't", "may", "does", "doesn't", "do", "don't", "did", "didn't", "would", "wouldn't")
)  # fmt: skip
#: The words of a list around its items.
_LIST_WORDS = frozenset((",", "and", "or", "then"))
#: Negations that may follow an object ("go to a, not b"); others ("a no-go zone") follow an article.
_NEGATIONS_AFTER_OBJECTS = frozenset(("not", "never", "without", "except", "but", "nor", "avoiding", "other"))
#: Verbs that follow an object as their subject ("A needs to come first"), never an article.
_VERBS_OF_OBJECTS = frozenset(("needs", "has", "gets", "comes", "goes", "stays", "remains", "lies", "sits"))
#: After "I", the modals and copulas of a pronoun ("I must", "I would") do not make it an object; "I is" does.
_PRONOUN_VERBS = frozenset(
    ("must", "should", "may", "might", "can", "could", "will", "would", "shall", "am", "have", "was", "were", "had",
     "also", "don't", "dont", "do", "did", "didn't", "just", "really")
)  # fmt: skip


def find_objects(words: Sequence[str], labels: Sequence[str]) -> dict[int, str]:
    """The positions in ``words`` (from :func:`crux_mj.language.lexicon.split_words`) that name objects, with their labels.

    Raises:
        InstructionError: If a word names an object the arena does not have.
    """
    known = {label.lower(): label for label in labels}
    words = list(words)
    found: dict[int, str] = {}
    start = 0
    for end in [i for i, w in enumerate(words) if PUNCTUATION.get(w) == "STOP"] + [len(words)]:
        letters = [i for i in range(start, end) if _letter(words, i)]
        capitals = [i for i in letters if words[i].isupper() and not _word_not_object(words, i, start)]
        chosen = capitals if capitals else [i for i in letters if words[i].islower()]
        if capitals:  # "visit c, A, and b": a small letter in a list beside capitals names an object too
            chosen = sorted(chosen + [i for i in letters if words[i].islower() and _listed(words, i, known)])
        for i in chosen:
            if _word_not_object(words, i, start):
                continue
            if words[i].lower() not in known:
                raise InstructionError(
                    f"the instruction names object {words[i]!r}, but the arena has only {', '.join(labels)}"
                )
            found[i] = known[words[i].lower()]
        start = end + 1
    return found


def _listed(words: list[str], i: int, known: dict[str, str]) -> bool:
    """Whether the small letter at ``i`` is an arena's object between list words ("c, A, and b", "never c or a")."""
    if words[i] not in known:
        return False
    before = words[i - 1].lower() if i > 0 else ""
    after = words[i + 1].lower() if i + 1 < len(words) else ""
    return before in _LIST_WORDS or after in _LIST_WORDS


def _letter(words: list[str], i: int) -> bool:
    word = words[i]
    return len(word) == 1 and word.isascii() and word.isalpha() and not is_enumerator(words, i)


def _word_not_object(words: list[str], i: int, sentence_start: int) -> bool:
    """Whether the letter at ``i`` is the article "a" or the pronoun "I" (module docstring)."""
    word = words[i]
    if word not in ("a", "A", "i", "I") or (word == "A" and i != sentence_start):
        return False
    if i + 1 >= len(words) or words[i + 1] in PUNCTUATION or _letter(words, i + 1) or is_enumerator(words, i + 1):
        return False
    following = words[i + 1].lower()
    if following[:1].isdigit():  # "1. A 2. C": a number follows an object, not an article
        return False
    kind, _ = phrase_at(words, i + 1, set())
    if word.lower() == "i":
        return following in _PRONOUN_VERBS or not (kind in _GOES_WITH_OBJECTS or following in _NEGATIONS_AFTER_OBJECTS)
    negation = kind == "NEG" and following in _VERBAL  # "A must not be entered": A is the subject
    return not (
        kind in _GOES_WITH_OBJECTS
        or negation
        or following in _NEGATIONS_AFTER_OBJECTS
        or following in _VERBS_OF_OBJECTS
    )
