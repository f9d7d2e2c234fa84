"""The instruction reader on GLTL-format commands: accuracy by kind, polarity errors and refusals, as JSON.

GLTL (Gopalan et al., RSS 2018) is a corpus of crowd-written commands for a robot among four
coloured rooms, each labelled with its LTL task. Its licence allows use that is not commercial,
so no part of it is held in this repository: give the path of a file in its format (one JSON
object a line, with ``sentence`` and ``ltl`` as lists of tokens).

Each command is turned into an instruction over the objects A-D as the measuring rules say
(``shared/data/gltl/README.md``): every colour word becomes its object, taking the room noun
after it and the article and size words before it ("the large navy room" is "B"); split
contractions are joined ("don t" is "don't"); the sentence gets a capital letter and a full
stop. Tasks with the placeholder rooms ``x_room`` and ``z_room`` are skipped. The reading is
judged by :func:`crux_mj.language.judging.judge`: right when the heaviest reading agrees with
the label on every visit sequence of up to 4 visits; a polarity error when it accepts a route
through an object the label forbids; a refusal is a miss.

The same judge reads a corpus in the blind corpus's format (``instruction``, ``objects``,
``intended``, optional ``also_acceptable`` and ``family``; ``tests/data/blind_dev.jsonl``): a top
reading is right when it agrees with the intended reading or one also acceptable, and polarity
errors are judged against the intended reading; figures are given by family.

Usage: python experiments/gltl_eval.py FILE [--misses N]
(``--misses N`` also prints up to N misses to stderr, for development; never paste GLTL's into the repository.)
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

from crux_mj.errors import FormulaSyntaxError
from crux_mj.language.judging import judge
from crux_mj.logic.formulas import Formula, parse_formula

LABELS = ("A", "B", "C", "D")
#: Colour words to objects (the measuring rules).
COLOURS = {
    **dict.fromkeys(("red", "pink", "orange"), "A"),
    **dict.fromkeys(("blue", "navy", "purple", "violet"), "B"),
    **dict.fromkeys(("green", "lime", "olive"), "C"),
    **dict.fromkeys(("yellow", "tan", "brown"), "D"),
}
ROOMS = {"red_room": "A", "blue_room": "B", "green_room": "C", "yellow_room": "D"}
PLACEHOLDERS = ("x_room", "z_room")
#: Words naming the room after its colour ("room", "area", "box", ...): they go with the colour.
ROOM_NOUNS = frozenset(
    ("room", "rooms", "rom", "area", "areas", "box", "boxes", "square", "squares", "rectangle", "rectangles",
     "rectangular", "rectanglular", "one", "ones", "colour", "color", "colored", "coloured", "place", "places",
     "space", "spaces", "region", "zone")
)  # fmt: skip
#: Words before a colour that go with it: an article and size words.
ARTICLES = frozenset(("the", "a", "an"))
SIZES = frozenset(("large", "small", "big", "little"))
#: Split contractions, joined again: ``don t`` is ``don't``.
CONTRACTED = frozenset(("don", "isn", "doesn", "can", "won", "shouldn", "aren", "didn", "wasn", "mustn", "wouldn"))
KINDS = {
    "F ( R & F R )": "X, then Y",
    "( F ( R ) & G ( ! R ) )": "avoid",
    "F ( ( R | R ) & F R )": "(X or Y), then Z",
    "F R": "one object",
}
_LTL = {"finally": "F", "globally": "G", "negation": "!", "and": "&", "or": "|", "(": "(", ")": ")"}


def instruction(tokens: list[str]) -> str:
    """The command's words as an instruction over A-D (module docstring)."""
    out: list[str] = []
    i = 0
    while i < len(tokens):
        word = tokens[i]
        if word in COLOURS:
            while out and out[-1] in SIZES:
                out.pop()
            if out and out[-1] in ARTICLES:
                out.pop()
            out.append(COLOURS[word])
            for _ in range(2):  # "rectangular room": at most two room words
                if i + 1 < len(tokens) and tokens[i + 1] in ROOM_NOUNS:
                    i += 1
            i += 1
            continue
        if word == "t" and out and out[-1] in CONTRACTED:
            out[-1] += "'t"
        else:
            out.append(word)
        i += 1
    text = " ".join(out)
    return text[:1].upper() + text[1:] + "."


def label(tokens: list[str]) -> tuple[Formula, str]:
    """The command's label as a formula over A-D, and its kind (:data:`KINDS`)."""
    text = " ".join(ROOMS.get(t, _LTL.get(t, t)) for t in tokens)
    shape = " ".join("R" if t in ROOMS else _LTL.get(t, t) for t in tokens)
    return parse_formula(text), KINDS.get(shape, "other")


def evaluate(path: Path, misses: int = 0) -> dict:
    """The figures for the file at ``path`` (printed by :func:`main`)."""
    total: Counter[str] = Counter()
    right: Counter[str] = Counter()
    among: Counter[str] = Counter()
    polarity: Counter[str] = Counter()
    refused: Counter[str] = Counter()
    refusal_words: Counter[str] = Counter()
    skipped = shown = 0
    misses_by_kind: dict[str, int] = defaultdict(int)
    with open(path, encoding="utf-8") as f:
        for line in f:
            if not line.strip():
                continue
            item = json.loads(line)
            if any(p in item["ltl"] for p in PLACEHOLDERS):
                skipped += 1
                continue
            try:
                meant, kind = label(item["ltl"])
            except FormulaSyntaxError:
                skipped += 1
                continue
            text = instruction(item["sentence"])
            verdict = judge(text, meant, LABELS)
            total[kind] += 1
            right[kind] += verdict.right
            among[kind] += verdict.among
            polarity[kind] += bool(verdict.polarity)
            refused[kind] += bool(verdict.refused)
            if verdict.refused:
                refusal_words[verdict.refused.split(":")[0][:60]] += 1
            if not verdict.right:
                misses_by_kind[kind] += 1
                if shown < misses:
                    shown += 1
                    print(f"{kind} | {text} | meant {meant} | read {verdict.top or verdict.refused}", file=sys.stderr)
    n = sum(total.values())

    def share(k: int, of: int) -> float:
        return round(k / of, 4) if of else 0.0

    return {
        "file": str(path),
        "instructions": n,
        "skipped": skipped,
        "accuracy": share(sum(right.values()), n),
        "intended_among_readings": share(sum(among.values()), n),
        "polarity_errors": sum(polarity.values()),
        "polarity_error_rate": share(sum(polarity.values()), n),
        "refusals": sum(refused.values()),
        "by_kind": {
            kind: {
                "instructions": total[kind],
                "accuracy": share(right[kind], total[kind]),
                "intended_among_readings": share(among[kind], total[kind]),
                "polarity_errors": polarity[kind],
                "refusals": refused[kind],
            }
            for kind in sorted(total)
        },
        "commonest_refusals": dict(refusal_words.most_common(5)),
    }


def evaluate_corpus(path: Path, misses: int = 0) -> dict:
    """The figures for a file in the blind corpus's format (module docstring)."""
    total: Counter[str] = Counter()
    right: Counter[str] = Counter()
    strict: Counter[str] = Counter()
    among: Counter[str] = Counter()
    polarity: Counter[str] = Counter()
    refused: Counter[str] = Counter()
    shown = 0
    with open(path, encoding="utf-8") as f:
        for line in f:
            if not line.strip():
                continue
            item = json.loads(line)
            labels = tuple(item["objects"])
            family = item.get("family", "all")
            meant = [parse_formula(item["intended"])] + [parse_formula(g) for g in item.get("also_acceptable", [])]
            verdicts = [judge(item["instruction"], m, labels) for m in meant]
            total[family] += 1
            right[family] += any(v.right for v in verdicts)
            strict[family] += verdicts[0].right
            among[family] += any(v.among for v in verdicts)
            polarity[family] += bool(verdicts[0].polarity)
            refused[family] += bool(verdicts[0].refused)
            if not any(v.right for v in verdicts) and shown < misses:
                shown += 1
                v = verdicts[0]
                print(
                    f"{item.get('id', '')} | {item['instruction']} | meant {meant[0]} | read {v.top or v.refused}",
                    file=sys.stderr,
                )
    n = sum(total.values())

    def share(k: int, of: int) -> float:
        return round(k / of, 4) if of else 0.0

    return {
        "file": str(path),
        "instructions": n,
        "accuracy": share(sum(right.values()), n),
        "accuracy_intended_only": share(sum(strict.values()), n),
        "intended_among_readings": share(sum(among.values()), n),
        "polarity_errors": sum(polarity.values()),
        "refusals": sum(refused.values()),
        "by_family": {
            family: {"instructions": total[family], "accuracy": share(right[family], total[family])}
            for family in sorted(total)
        },
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", type=Path, help="a jsonl file in GLTL's format, or in the blind corpus's")
    p.add_argument("--misses", type=int, default=0, help="also print up to this many misses to stderr (default 0)")
    args = p.parse_args()
    if not args.file.is_file():
        sys.exit(f"gltl_eval.py: error: {args.file} is not a file")
    with open(args.file, encoding="utf-8") as f:
        first = json.loads(next((line for line in f if line.strip()), "{}"))
    if "instruction" in first and "intended" in first:
        print(json.dumps(evaluate_corpus(args.file, args.misses), indent=1))
    elif "sentence" in first and "ltl" in first:
        print(json.dumps(evaluate(args.file, args.misses), indent=1))
    else:
        sys.exit(f"gltl_eval.py: error: {args.file} is in neither GLTL's format nor the blind corpus's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
