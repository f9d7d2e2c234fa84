"""The speaker model: how a person phrases a task, and so how likely each reading of a phrasing is.

A speaker has an *intent* over three objects x, y, z (one of :data:`INTENTS`, each as likely,
the roles a uniformly random assignment of the objects) and says it with one of the
intent's *phrasings* (:data:`PHRASINGS`, with the probabilities given). Three phrasings are
shared by two intents, and these are the ambiguities the interpreter weighs
(:mod:`crux_mj.language.reading`):

* "x and y, then z." is said for "x, then y, then z" (a lazy *and*) and for "x and y in
  any order, then z": is the *and* ordered?
* "x or y, then z." is said for the inclusive and for the exclusive *or*: is it inclusive?
* "Go to x, then z after y." is said for "x, then y, then z" (*after* attaches to the
  nearest clause) and for "y, then x, then z" (it attaches to the whole): which?

The weight of each reading is its posterior under this model (:func:`construction_weights`):
the probability of the intent times that of the phrasing, normalised over the intents that
produce the words. The benchmark's tasks are drawn from the same model (:func:`sample_intent`,
:func:`phrase`), so its ground truth and the interpreter's prior are the same, stated here.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..logic.formulas import Always, And, Eventually, Formula, Not, Or, Prop, conjunction, ordered_visit

#: The intents, each drawn with the same probability.
INTENTS = ("sequence", "pair_then", "or_then", "xor_then", "sequence_avoiding")

#: Each intent's phrasings and their probabilities. ``{x}``, ``{y}``, ``{z}`` are the intent's
#: roles; for the symmetric intents (``pair_then``, ``or_then``, ``xor_then``) the speaker says
#: x and y in a random order, half the time each. ``construction`` names a shared, ambiguous
#: phrasing and, for the *after* phrasings, which attachment it was said with.
PHRASINGS: dict[str, tuple[tuple[str, float, str], ...]] = {
    "sequence": (
        ("Please visit {x}, then {y}, then {z}.", 0.10, ""),
        ("Go to {x}, then {y}, then {z}.", 0.10, ""),
        ("Visit {x}, {y}, {z}, in that order.", 0.10, ""),
        ("First reach {x}, after that {y}, after that {z}.", 0.10, ""),
        ("Head to {x} and then {y} and then {z}.", 0.10, ""),
        ("Start with {x}, then make your way to {y}, and finally {z}.", 0.10, ""),
        ("{x} and {y}, then {z}.", 0.15, "and"),
        ("Go to {x}, then {z} after {y}.", 0.15, "after:nearest"),
        ("Go to {y}, then {z} after {x}.", 0.10, "after:whole"),
    ),
    "pair_then": (
        ("{x} and {y}, then {z}.", 0.50, "and"),
        ("Both {x} and {y} before {z}.", 0.25, ""),
        ("Stop by {x} and {y} in any order, then {z}.", 0.25, ""),
    ),
    "or_then": (
        ("{x} or {y}, then {z}.", 0.60, "or"),
        ("Either {x} or {y}, or both, then {z}.", 0.40, ""),
    ),
    "xor_then": (
        ("{x} or {y}, then {z}.", 0.40, "or"),
        ("Either {x} or {y} but not both, then swing by {z}.", 0.60, ""),
    ),
    "sequence_avoiding": (
        ("Visit {x}, then {y}, and never touch {z}.", 0.50, ""),
        ("Go to {x} then {y}, avoiding {z}.", 0.50, ""),
    ),
}
_SYMMETRIC = ("pair_then", "or_then", "xor_then")


@dataclass(frozen=True)
class Intent:
    """What the speaker means: an intent of :data:`INTENTS` with its roles."""

    kind: str
    x: str
    y: str
    z: str

    @property
    def goal(self) -> Formula:
        """The intent as an LTLf task."""
        x, y, z = Prop(self.x), Prop(self.y), Prop(self.z)
        if self.kind == "sequence":
            return ordered_visit((self.x, self.y, self.z))
        if self.kind == "pair_then":
            return And(Eventually(And(x, Eventually(z))), Eventually(And(y, Eventually(z))))
        either = Eventually(And(Or(x, y), Eventually(z)))
        if self.kind == "or_then":
            return either
        if self.kind == "xor_then":
            return And(either, Not(And(Eventually(x), Eventually(y))))
        return conjunction([ordered_visit((self.x, self.y)), Always(Not(z))])


def sample_intent(labels: tuple[str, ...], rng: np.random.Generator) -> Intent:
    """An intent drawn as the speaker draws it: a kind uniformly, then the roles by a random permutation."""
    kind = INTENTS[int(rng.integers(len(INTENTS)))]
    x, y, z = (labels[int(i)] for i in rng.permutation(len(labels))[:3])
    return Intent(kind, x, y, z)


def phrase(intent: Intent, rng: np.random.Generator) -> str:
    """The speaker's words for ``intent``: a phrasing drawn with its probability (and, for a symmetric intent,
    x and y in a random order)."""
    options = PHRASINGS[intent.kind]
    template = options[int(rng.choice(len(options), p=[p for _, p, _ in options]))][0]
    x, y = (intent.x, intent.y)
    if intent.kind in _SYMMETRIC and rng.random() < 0.5:
        x, y = y, x
    return template.format(x=x, y=y, z=intent.z)


@lru_cache(maxsize=1)
def construction_weights() -> dict[str, dict[str, float]]:
    """The posterior of each reading of each ambiguous phrasing, under the speaker model (module docstring).

    Returns:
        ``{"and": {"ordered": w, "any order": 1 - w}, "or": {"inclusive": .., "exclusive": ..},
        "after": {"nearest": .., "whole": ..}}``.
    """
    roles = {kind: (3 if kind in _SYMMETRIC else 6) for kind in INTENTS}  # intents per kind over three objects

    def likelihood(kind: str, construction: str) -> float:
        """P(a given wording | one intent of this kind), for the wording of ``construction``."""
        p = sum(prob for _, prob, c in PHRASINGS[kind] if c == construction)
        return p / 2 if kind in _SYMMETRIC else p  # a symmetric intent says its pair in either order

    def posterior(options: dict[str, tuple[str, str]]) -> dict[str, float]:
        mass = {name: likelihood(kind, c) / roles[kind] for name, (kind, c) in options.items()}
        total = sum(mass.values())
        return {name: m / total for name, m in mass.items()}

    return {
        "and": posterior({"ordered": ("sequence", "and"), "any order": ("pair_then", "and")}),
        "or": posterior({"inclusive": ("or_then", "or"), "exclusive": ("xor_then", "or")}),
        "after": posterior({"nearest": ("sequence", "after:nearest"), "whole": ("sequence", "after:whole")}),
    }


def every_phrasing(labels: tuple[str, str, str]) -> list[tuple[Intent, str]]:
    """Every intent over three objects with every phrasing the speaker may use for it (for tests)."""
    out = []
    for kind in INTENTS:
        for x, y, z in itertools.permutations(labels):
            for template, _, _ in PHRASINGS[kind]:
                out.append((Intent(kind, x, y, z), template.format(x=x, y=y, z=z)))
    return out
