"""The reader's words: each known word or phrase has one kind, and the text becomes a list of tokens.

A kind says what a word does to the objects near it (:mod:`crux_mj.language.grammar` reads them):

* roles: ``VISIT`` (go to, reach, touch ...), ``PATH`` (through, via: a waypoint on the way to
  the goal), ``NEG`` (never, avoid, without, off limits ...), ``POSTPONE`` (hold off on, wait
  to: not yet, but later), ``OPTIONAL`` (if you like), ``PERMIT`` (is fine to);
* order: ``SEQ`` (then, after that), ``FIRST``, ``LAST``, ``ORDINAL`` (second, third),
  ``AFTER`` / ``BEFORE`` / ``UNTIL`` with an object, ``PRE`` (before that), ``ONLY`` (strict
  "only after"), ``ANY_ORDER``, ``IN_ORDER``, ``SEPARATELY``;
* groups: ``AND``, ``OR``, ``NOR``, ``EITHER``, ``BOTH``, ``NEITHER``, ``OR_BOTH``,
  ``NOT_BOTH``; quantifiers ``ALL`` (every object), ``REST`` (the others), ``NONE`` (nothing
  else), ``ANY`` (one of); ``PRON`` (it, them, there: the group named before);
* ``COPULA`` (is, must be: a negation after it applies to the object before it);
* punctuation: ``COMMA``, ``BREAK`` (; : - and brackets), ``STOP`` (. ! ?), ``NUM`` (list
  numbers: 1), (ii), b));
* ``FILLER``: known words that change nothing (the, please, robot ...). Every other word is
  ``UNKNOWN``; the grammar never lets an unknown word next to an object decide its role.

Phrases are matched longest first, so "stay away from" is one ``NEG`` and "after that" one ``SEQ``.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass


def _words(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split("|") if p.strip())


_KINDS: dict[str, tuple[str, ...]] = {
    "VISIT": _words(
        """visit | visits | visited | visiting | go | goes | going | gone | went | go to | go over to | go on to
        | go into | go in to | get | got | getting | get to | get over to | get into | reach | reaches
        | reached | reaching | collect | gather | cover | head off to | set off to | set off for | off to | go off to
        | heading off to | enter | enters | entered | entering | touch | touches | touched | touching | tap | tag
        | hit | see | seen | check | check out | arrive | arrives | arrived | arriving | head | heads
        | heading | headed | move | moves | moving | moved | move on to | travel | travels | travelling
        | traveling | travelled | traveled | proceed | proceeds | proceeding | walk | walks | walking | drive
        | drives | driving | navigate | navigates | navigating | come | comes | coming | came | come by
        | stop at | stop by | stopping by | stopped by | stops at | swing by | swing over to | swinging by
        | drop by | drop in at | pop over to | pop by | make your way | make your way to | make your way over to
        | make it to | make for | be at | been to | been at | pay a visit to | a visit to | visit to
        | visits to | call at | set foot on | set foot in | setting foot on | setting foot in | step on
        | step into | land on | continue | continues | continuing | continue to | keep going | carry on
        | return to | go back to | back to | come back to | to | into | in to | towards | toward | onto
        | destination | target | goal | approach | arrival at | arrive in | go near | going near | near | find | lead | leads
        | reaching for | navigate to | stop in | gain access to | access | progress | progress to
        | on the way to | on your way to | en route to | when proceeding to | while proceeding to
        | when going to | while going to | while heading to | when heading to | in going towards
        | in going to | on its way to | on the way into | up to | over to | down to | on to | trip to
        | a trip to | a stop at | stop off at | grab | pick up | fetch | deliver | drop off | bring | bring it to | take it to | drop it at | drop it off at | drop it in | photograph | inspect | refuel
        | recharge | hop over to | run to | roll to | roll over to""",
    ),
    "PATH": _words(
        """through | thru | throught | via | by way of | pass through | passes through | passing through
        | passed through | passed | pass | passes | passing | pass by | passing by | cross | crosses | crossing
        | crossed | across | use | uses | using | used | take | takes | taking | took | traverse | traversing
        | from | starting from | route through | swing past | go past | goes past | going past | drive past | move past | by going through | by passing through | by using
        | by taking | past | route past | the route past | cut across | cut through | cutting across | cutting through | go through | goes through | going through | went through | travel through
        | move through | moving through | walk through | drive through | in from | out of | by | detour through | a detour through | detour via | a detour via | detour by | follow | follows the path
        | follow the path""",
    ),
    "NEG": _words(
        """not | no | never | never once | not once | never ever | don't | dont | do not | does not | doesn't | doesnt | did not | didn't | isn't
        | isnt | aren't | arent | is not | are not | must not | mustn't | mustnt | should not | shouldn't
        | shouldnt | may not | cannot | can't | cant | can not | won't | wont | will not | wouldn't | wouldnt | couldn't | couldnt | without | avoid
        | avoids | avoided | avoiding | except | excepting | excluding | apart from | aside from | exclude | but not | other than
        | rather than | instead of | opposite of | the opposite of | non | none of | skip | skips | skipping
        | skipped | bypass | bypasses | bypassing | circumvent | circumventing | go around | going around
        | goes around | detour around | a detour around | route around | steer around | around | dodge | dodging | evade | evading | shun | shunning | miss | missing
        | forget | forgetting | ignore | ignoring | omit | omitting | leave out | steer clear of
        | steering clear of | steers clear of | stay clear of | staying clear of | steer well clear of | steering well clear of | steer away from | steering away from | move away from
        | stay away | keep away | steer completely clear of | stay completely clear of
        | keep completely clear of | stay completely away from | keep completely away from | steering completely clear of | stay well clear of
        | keep well clear of | keep well away from | stay well away from | keep clear of
        | keeping clear of | clear of | stay away from | staying away from | stays away from
        | keep away from | keeping away from | away from | stay out of | staying out of | keep out of
        | keeping out of | stay off | keep off | keeping off | off | refrain from | abstain from
        | under no circumstances | under no condition | under no conditions | on no account | by no means
        | in no way | at no point | at no time | in no case | off limits | forbidden
        | prohibited | banned | not allowed | disallowed | out of bounds | no go | taboo | untouched
        | unvisited | left alone | leave alone | leave it alone | a miss | a wide berth | wide berth | lava | dangerous | hazardous | unsafe
        | closed | blocked | broken | restricted | toxic | repaired | under repair | out of order
        | out of the question | off the table | spill | a spill | being repaired | slippery | wet | flooded | icy | muddy | on fire | fragile | occupied
        | locked | hazard | hazards | a hazard | danger | a danger | trap | a trap
        | rather not | i'd rather not | rather you didn't | i'd rather you didn't | i'd prefer you didn't | prefer not to | nor | keep your distance from | at a distance from | far from""",
    ),
    "POSTPONE": _words("hold off on | hold off | wait to | wait before | postpone | delay | put off"),
    "OPTIONAL": _words(
        "if you like | if you want | if you wish | if you feel like it | optionally | optional | is optional | is fine"
        " | is okay | is ok | are fine | are okay | is acceptable | no need to avoid | don't need to avoid"
        " | do not need to avoid | needn't avoid | don't bother with | do not bother with | is not needed"
        " | isn't needed | is not necessary | isn't necessary | is not required | isn't required"
    ),
    "PERMIT": _words("fine to | ok to | okay to | allowed to | free to | permitted to"),
    "SEQ": _words(
        """then | and then | after that | and after that | afterwards | afterward | and afterwards | next
        | and next | later | later on | subsequently | followed by | thereafter | from there | after this
        | after which | once there | once done | when done | stop when | stop once | stop after
        | and stop when | then stop once | from here | and then to | after that to | move on | go on
        | come next | comes next""",
    ),
    "FIRST": _words(
        """first | firstly | first of all | at first | initially | to begin | to begin with | to start
        | to start with | begin | begins | begin with | begin at | begin by | start | starts | start with
        | start at | start by | start off at | start off by | start off with | lead off with | lead with | open with | kick off with | starting with | starting at | kick off
        | kick off at | kick things off | kick things off at | as a first step | first step | first stop
        | the first stop | step one | 1st | before anything else | first thing | the first thing
        | first object | the first object | your first stop | first destination""",
    ),
    "LAST": _words(
        """last | lastly | finally | and finally | last of all | at last | at the end | in the end | end | ends
        | end at | end with | end by | end up | end up at | end up in | end up on | ends up in | ends up at
        | ending at | ending with | ending up at | ends at | finish | finish at | finish with | finish by
        | finish up at | finishing at | finishing with | final | final stop | final destination | the final stop
        | last stop | the last stop | last thing | the last thing | last object | the last object | wrap up
        | wrap up at | wrap up with | wrap things up at | terminate | terminate at | terminating at | conclude
        | conclude at | conclude with | for last | for the end | ultimately | as a last step | last step | end your route at""",
    ),
    "ORDINAL": _words(
        """second | secondly | third | thirdly | fourth | fourthly | 2nd | 3rd | 4th | 5th | step two
        | step three | step four | as a second step | as a third step | second stop | third stop
        | fourth stop""",
    ),
    "AFTER": _words(
        """after | once | when | having | having first | following | upon | as soon as | later than | no earlier than | not earlier than | no sooner than
        | comes after | come after | follows | after visiting | only when | only if | if and only if | preceded by
        | is preceded by | be preceded by | on the condition that | on condition that
        | but only if | provided | provided that | as long as""",
    ),
    "BEFORE": _words(
        """before | prior to | ahead of | earlier than | precedes | precede | preceding | comes before
        | come before | sooner than | in advance of | previous to""",
    ),
    "BETWEEN": _words("between | in between | somewhere between"),
    "PRE": _words(
        "before that | before this | before doing so | beforehand | earlier | prior to that | before then | on the way there"
        " | on your way there | en route there | on its way there | along the way there"
    ),
    "UNTIL": _words("until | till | 'til | til | unless | up until | until after | till after"),
    "ONLY": _words("only | only ever | solely | strictly only | stick to | keep to | confine yourself to"),
    "AND": _words(
        "and | as well as | plus | along with | together with | and also | & | in addition to | while | whilst"
    ),
    "OR": _words("or | or else | alternatively | or otherwise"),
    "EITHER": _words("either"),
    "BOTH": _words("both"),
    "NEITHER": _words("neither"),
    "OR_BOTH": _words("or both | or even both | possibly both | or maybe both | and or"),
    "NOT_BOTH": _words(
        "but not both | never both of them | not both of them | but not both of them | not both | and not both | never both | but never both | only one of them | just one of them"
    ),
    "ALL": _words(
        """every object | every one | everything | all objects | all the objects | all of the objects
        | all three | all four | all three objects | all four objects | each object | all | every | each
        | everywhere | each one | every single object | all of them"""
    ),
    "REST": _words(
        "the rest | the others | the remaining objects | the remaining ones | the other objects | all the others"
        " | everything else | anything else | all else | all other objects | any other object | any other objects"
        " | every other object | other objects | others"
    ),
    "NONE": _words(
        """nothing | nowhere | nothing else | nowhere else | no other object | no other objects | no other place
        | no other places | none else | no where else | nothing but | no other | no objects | no object
        | no place | no places | no rooms | not a single other"""
    ),
    "ANY": _words(
        """any one of | one of | exactly one of | precisely one of | any of | either of | at least one of
        | one of the following | any single one | any one | whichever one | any | some | just one of | only one of
        | a single one of | whichever of | either one of | either one | anything | anywhere | any place | any object | any room | choose between | pick between | select between | decide between"""
    ),
    "PRON": _words(
        """it | them | those | these | there | doing so | do so | do this | do that | doing this | doing that | that one | this one | both of those
        | both of them | either of them | one of them | each of them | which | that is done | that's done
        | this is done | that is finished | it is done | that place | that object | the latter | the following
        | any of these | any of the following | all of these | all of the following | each of these | these objects
        | the following objects | one of these | either of these | both of these"""
    ),
    "SEPARATELY": _words(
        "separately | independently | also | at some point | at some other point | at another point"
        " | at some stage | at some time | at some other time | sometime | some time"
    ),
    "ANY_ORDER": _words(
        """in any order | in either order | in no particular order | no particular order | in whatever order
        | in whichever order | any order | either order | whatever order | whichever order | order does not matter
        | order doesn't matter | the order does not matter | the order doesn't matter | regardless of order
        | order irrelevant | in any sequence | either one first | whichever first | either first | in random order
        | any sequence | don't mind which comes first | i don't mind which comes first | don't care which comes first
        | i don't care which comes first | doesn't matter which comes first | it doesn't matter which comes first"""
    ),
    "IN_ORDER": _words(
        """in that order | in this order | in order | in the order given | in the order listed | in sequence
        | one after the other | one after another | respectively | in turn | sequentially | consecutively
        | in the given order | in the stated order | in the same order | in the order written
        | in alphabetical order | alphabetical order | alphabetically"""
    ),
    "COPULA": _words(
        """is | are | be | being | was | were | must | should | may | might | can | could | will | would | shall
        | has to be | have to be | needs to be | need to be | has to | have to | needs to | need to | ought to
        | is supposed to | remain | remains | stay | stays | is to be | are to be
        | must be | should be | must remain | should remain | gets | 's | is being | are being | has been | have been | been"""
    ),
    "FILLER": _words(
        """the | a | an | please | kindly | pls | robot | robots | you | your | yours | you're | youre | you've
        | you'll | you'd | yourself | we | we're | i | i'm | i'd | i've | me | my | us | our | let | let's | lets
        | of | on | in | at | for | with | by | up | down | over | about | its | it's | their | they | they're
        | that | this | these ones | so | and so | such | as | if | if you could | if you can | if possible
        | whatever happens | no matter what | oh | okay | ok | well | now | here | here's | here is
        | right | right away | straight | straight away | straightaway | directly | immediately | quickly
        | slowly | carefully | safely | too | as well | again | just | simply | really | actually
        | eventually | somewhere | in the middle
        | the middle | middle | between | sure | make sure | ensure | be sure | be careful | careful | want
        | wants | wanted | need | needs | needed | like | would like | love | have | has | had | do | does | did
        | doing | done | finished | complete | completed | try | tries | attempt | aim | plan | plans | task
        | tasks | job | mission | route | routes | path | paths | way | ways | trip | journey | itinerary | tour
        | look | a look | room | rooms | rom | area | areas | box | square | squares | rectangle | rectangular
        | rectanglular | place | places | spot | spots | space | spaces | region | zone | zones | door | doors
        | hallway | passage | side | object | objects | thing | things | item | items | one | ones | point
        | points | stop | stops | step | steps | location | locations | position | cell | cells | landmark
        | landmarks | other | another | else | same | different | opposite | own | colour | color | white
        | black | large | small | big | little | whole | entire | time | times | entire time | whole time
        | the whole time | the entire time | throughout | at any time | at all times | at all | entirely
        | completely | totally | altogether | ever | even | at any point | under any circumstances
        | in any case | whatsoever | anywhere | anywhere near | close to | next to | by the way | order
        | sequence | matter | matters | irrelevant | up to you | your choice | choose | chooses | pick | picks
        | decide | whichever | whatever | either way | suits | suit | fine | ok | okay | good | nice | great
        | enough | will do | would do | is all | that's all | all i ask | all i need | all you need | all i want | all that is needed | all you have to do
        | all you need to do | works | work | can do | able
        | allowed | permitted | rule | rules | only rule | goal is | target is | leave | leaves | leaving
        | exit | exits | exiting | stay on | remain on | wait | waiting | following | given | listed | below
        | above | these | tasks are | then it | ready | go ahead | start moving | following ones | each of
        | closer | closest | nearer | nearest | shortest | quickest | fastest | far | away | today
        | tomorrow | testing | test | new | old | think | guess | suppose | because | since | due to | so that
        | in order to | though | although | however | but | yet | while | whilst | meanwhile | along | along the way
        | on the way | on your way | on the route | en route | at the same time | keep | keeps | keeping
        | make | makes | making | made | give | gives | giving | pay | paying | set | sets | be | being
        | wheels | foot | feet | hand | hands | floor | ground | inside | outside | within | in there
        | go in | head in | get in | come in | one square | first square | square you end up on
        | which leads | leads to | that leads | it takes | takes you | while being | being sure | sure to
        | stepping | instead | them all | both | either one | a single | single | any single | at least
        | at one point | at first glance | as you please | as you like
        | choice | your pick | options | option | possible | possibly | maybe | perhaps | probably | than
        | gain | only task | only thing | only place | only one | moment | second time | twice
        | once more | another time | route should | your route | the route | the path | the robot | i want | i need | i think | ask | asks | asked | tell | telling | told | there is | there are
        | there's | is there | always | out | what | what's | who | whom | whose | where | wherever
        | how | why | whether | very | quite | fairly | pretty | still | already | soon | tonight | morning
        | day | days | quick | fast | slow | short | long | brief | easy | simple | usual | normal | regular
        | tiny | huge | nearby | definitely | certainly | surely | especially | left | road | street | labelled | labeled | called | named | marked | whenever | whenever you like | wheel | happen | happens | under any condition | under any conditions | and not earlier | not earlier
        | not sooner | and not sooner | and not before | no earlier | dare | you dare | put | acceptable | convenient | allowed too | happy | certain | clear | important | necessary | essential | main | real
        | best | better | own | errand | errands | list | instruction | instructions | stage | leg | part
        | turn | moment | beginning | world | map | arena | grid | field | machine | bot | agent | drone | car
        | vehicle | battery | charge | direction | run | know | believe | mean | say | said | help | hope
        | wish | remember | manage | prefer | hurry | rush | would you mind | do you mind | would you | could you
        | can you | will you | at all costs | cost | costs | whatever you do | no matter | yet | it'll | i'll | we'll
        | they'll | you will | we will | i will | let me | okay then | alright | all right | good luck | go ahead and
        | thing | something | anything | somebody | anybody | someone | anyone | everyone
        | sort of | kind of | a bit | a little | lot | lots | many | much | more | most | less | few
        | several | number | couple | pair | two | three | four | five | yours | yours to choose | to choose
        | that way | this way | the way | on foot | by yourself | ask you | asking | requested | request
        | required | require | requires | supposed | supposed to | expected | expected to | meant to
        | hello | hi | thanks | thank you | cheers | dear | sir | madam | like the plague | am | i am | save
        | exactly | precisely | strictly | behind | behind you | safe | alone | doesn't matter | does not matter
        | it doesn't matter which | it does not matter which | not important | is not important | unimportant
        | not specified | is not specified | no matter which | don't worry | do not worry | never mind
        | no problem | no worries | without delay | without stopping | without hesitation | without hesitating
        | no rush | site | sites | station | stations | marker | markers | tile | tiles | checkpoint | checkpoints
        | waypoint | waypoints | corner | pad | pads | node | nodes | beacon | beacons | at least once | hoping | hoped
        | handier | handy | easier | easiest | more convenient | most convenient | don't care which | i don't care which
        | do not care which | don't mind which | i don't mind which | snack | a snack | picture | a picture | photo
        | a photo | sample | a sample | parcel | a parcel | package | a package | delivery | reading | a reading
        | measurement | plot | chart | map out | halfway | halfway through | sorry | cup | a cup | tool | tools | a tool | signal | a signal | window | itself
        | themselves | that's | that's where | if that's easier | which is | if it's no trouble | if it is no trouble | no trouble | keys | key | fell | something fell | boss | report | a report
        | closes | closes later | far apart | apart | that's it | that is it | so please | sensor | sensor check | swap | battery swap | camera | checking
        | needs checking | opens | door | get round to it | get around to it | whenever you get round to it
        | whenever you get around to it | er | erm | um | uh | oops | otherwise | given that | seeing that | fall | falls | falls after | charger | the charger | charging station | sorted | is sorted | safety
        | for safety reasons | safety reasons | reasons | reason | so kind as to | be so kind as to | kind enough to
        | if you wouldn't mind | if you don't mind | if you do not mind | if it's not too much trouble
        | if it is not too much trouble | not too much trouble | anything goes | goes off | go off | objective
        | objectives | alarm | battery | low | parcel at | the parcel | no exceptions | no exception | without exception | spend | spend time | linger | only need to | only needs to | only have to | only has to | you only need | don't hurry | don't rush | not necessarily | no need to hurry | if not | not only""",
    ),
}

#: Kinds that are punctuation rather than words.
PUNCTUATION = {
    ",": "COMMA",
    ";": "BREAK",
    ":": "BREAK",
    "-": "BREAK",
    "(": "BREAK",
    ")": "BREAK",
    ".": "STOP",
    "!": "STOP",
    "?": "STOP",
}

_PHRASES: dict[tuple[str, ...], str] = {}
for _kind, _phrases in _KINDS.items():
    for _phrase in _phrases:
        _PHRASES.setdefault(tuple(_phrase.split()), _kind)  # the first kind listed wins a clash
_LONGEST = max(len(p) for p in _PHRASES)

_ROMAN = re.compile(r"^(i{1,3}|iv|v|vi{0,3}|ix|x)$")
_TOKEN = re.compile(r"\d+(?:st|nd|rd|th)\b|\d+|[^\W\d_]+(?:'[^\W\d_]+)*|'[^\W\d_]+|[,;:.!?()\-&]")


@dataclass(frozen=True)
class Token:
    """One token: its kind, its words as written, and where they are in the list of words (``start`` to ``end``).

    For an object, ``kind`` is ``OBJ`` and ``label`` the object's label.
    """

    kind: str
    text: str
    start: int
    end: int
    label: str = ""


def normalise(text: str) -> str:
    """The text with typographic quotes and dashes made plain, and words joined by hyphens split.

    "Don’t" is "Don't"; a dash between spaces is a break; "no-go" is "no go"; "A/B" is "A or B".
    """
    text = text.replace("\u2019", "'").replace("\u2018", "'").replace("\u02bc", "'")
    text = re.sub(r"[\u201c\u201d\"`]", " ", text)
    text = re.sub(r"'([A-Za-z])'", r"\1", text)  # "go to 'A'": a quoted label
    text = re.sub(r"[\u2010-\u2015\u2212]", " - ", text)
    text = re.sub(r"(?<=[^\W\d_])-(?=[^\W\d_])", " ", text)
    text = re.sub(r"\band\s*/\s*or\b", " or both ", text, flags=re.IGNORECASE)
    return re.sub(r"(?<=\w)\s*/\s*(?=\w)", " or ", text)


def split_words(text: str) -> list[str]:
    """The words and punctuation marks of (normalised) ``text``, in order."""
    return _TOKEN.findall(normalise(text))


def word_kind(word: str) -> str:
    """The kind of one word on its own (punctuation, or its one-word phrase), ``UNKNOWN`` if none."""
    if word in PUNCTUATION:
        return PUNCTUATION[word]
    if word.isdigit():
        return "NUM"
    return _PHRASES.get((word.lower(),), "UNKNOWN")


def phrase_at(words: list[str], i: int, stop: set[int]) -> tuple[str, int]:
    """The longest known phrase starting at ``words[i]`` (not running into an index of ``stop``): (kind, length).

    A phrase whose first word is an inflection of a known one ("stopped at", "circumvented") is known too.
    Returns ``("UNKNOWN", 1)`` when no phrase starts there.
    """
    for first in [words[i].lower()] + _lemmas(words[i].lower()):
        for n in range(min(_LONGEST, len(words) - i), 0, -1):
            if any(j in stop for j in range(i, i + n)):
                continue
            kind = _PHRASES.get((first,) + tuple(w.lower() for w in words[i + 1 : i + n]))
            if kind is not None:
                return kind, n
    return "UNKNOWN", 1


def _lemmas(word: str) -> list[str]:
    """Candidate base forms of an inflected word: "stopped" -> "stop", "circumvented" -> "circumvent", "tries" -> "try"."""
    if len(word) < 5 or not word.isalpha():
        return []
    out = []
    for suffix in ("ing", "ed", "es", "s"):
        if word.endswith(suffix):
            stem = word[: -len(suffix)]
            out += [stem, stem + "e"]
            if len(stem) > 2 and stem[-1] == stem[-2]:
                out.append(stem[:-1])
            if stem.endswith("i"):
                out.append(stem[:-1] + "y")
    return [w for w in out if w != word]


def is_enumerator(words: list[str], i: int) -> bool:
    """Whether ``words[i]`` numbers a list item: a number (``1)``, ``2.``, ``step 3``), or a small letter or
    roman numeral before a closing bracket (``b)``, ``(ii)``)."""
    word = words[i]
    if word.isdigit():
        return True
    after = words[i + 1] if i + 1 < len(words) else ""
    if after == "." and _ROMAN.match(word):  # "i. go to B ii. go to A": roman numerals numbering items
        return len(word) > 1 or any(w == "ii" and v == "." for w, v in itertools.pairwise(words))
    return after == ")" and (len(word) == 1 and word.islower() or bool(_ROMAN.match(word)))
