"""The answer parser: generated answers over real menus are read as meant, or as a named failure.

Real menus come from test episodes advanced by the heuristic agents (go-to, explore, grasp, put, transport,
message options). Answers are generated from the forms a model writes (a letter ending a sentence,
`option X`, an option's text after `Answer:` or inside a sentence, a label then the text) around
ordinary English in which `I`, `A`, `Is`, `Go`, `OK` occur as words.
"""

import functools
import time
import unicodedata

import jax
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import PARAMS
from jaxworld import dynamics, episodes
from jaxworld import types as T
from jaxworld.policies.heuristic import heuristic_policy
from jaxworld.text import host as H
from jaxworld.text import menu as M
from jaxworld.text import parse as P

OK, NO, SEVERAL = P.ParseStatus.OK, P.ParseStatus.NO_OPTION, P.ParseStatus.SEVERAL_OPTIONS


@functools.lru_cache(maxsize=None)
def _advance():
    def run(spec, rounds):
        s = dynamics.reset(spec, PARAMS)
        return jax.lax.fori_loop(
            0, rounds, lambda i, s: dynamics.step_until_decision(s, heuristic_policy(None, s, PARAMS), PARAMS), s)

    return jax.jit(jax.vmap(run, in_axes=(0, None)))


@functools.lru_cache(maxsize=None)
def real_menus() -> tuple[tuple[M.Option, ...], ...]:
    """Menus of both agents of 8 test episodes after 0 to 40 decision rounds, with an open message option,
    a written message option, or none."""
    specs = episodes.specs(episodes.split_ids("test", 8))
    menus = []
    for rounds in (0, 4, 12, 25, 40):
        hb = H.HostBatch(_advance()(specs, rounds), PARAMS)
        for e in range(hb.size):
            ep = hb.episode(e)
            for a in range(PARAMS.num_agents):
                menus.append(tuple(M.build_menu(ep, a, allow_message=True)))
                menus.append(tuple(M.build_menu(ep, a, message="I take the kitchen, Bob.")))
                menus.append(tuple(M.build_menu(ep, a, allow_message=False)))
    return tuple(dict.fromkeys(menus))


def test_real_menus_hold_every_kind_of_option():
    skills = {o.command.skill for menu in real_menus() for o in menu}
    assert skills >= {T.Skill.GO_TO, T.Skill.EXPLORE, T.Skill.GRASP_TARGET, T.Skill.GRASP_CONTAINER, T.Skill.PUT_IN,
                      T.Skill.TRANSPORT, T.Skill.SEND_MESSAGE}
    assert any(o.letter == "I" for menu in real_menus() for o in menu)  # the pronoun is a letter of some menus


# Ordinary English: `I` and `A` as words (`A` only where an article is capitalised: starting a sentence),
# capitalised and all-capital words, but no option letter.
_VERBS = ["think", "will", "would", "should", "guess", "believe", "prefer", "want to", "need to", "am sure", "can",
          "choose to", "see", "suggest we", "explore", "go"]
_NOUNS = ["good choice", "quick look", "better plan", "safe move", "plan", "short walk", "reasonable idea", "room",
          "first step", "container", "target"]
_WORDS = ["the", "best", "room", "now", "then", "we", "should", "go", "is", "it", "explore", "next", "kitchen", "to",
          "and", "or", "not", "with", "because", "closest", "time", "of", "in", "on", "at", "by", "up", "object",
          "target", "bed", "plan", "OK", "TV", "Bob", "Alice", "I'm", "I'll", "I'd", "I've", "do", "go to", "grasp",
          "put", "transport", "message", "the room", "current", "first", "an", "apple", "as"]
_OPENERS = ["Is", "Go", "So", "Then", "Well", "Hmm", "Yes", "No", "OK", "Okay", "My", "The", "We", "Let's", "Bob",
            "Alice", "Now", "First"]

_pronoun = st.sampled_from(_VERBS).map(lambda v: f"I {v}")
_article = st.sampled_from(_NOUNS)
_middle = st.one_of(st.sampled_from(_WORDS), _pronoun, _article.map(lambda n: f"a {n}"))
_opener = st.one_of(st.sampled_from(_OPENERS), _pronoun, _article.map(lambda n: f"A {n}"))
sentence = st.builds(lambda first, rest: " ".join([first] + rest), _opener, st.lists(_middle, max_size=6))
prose = st.lists(sentence, min_size=1, max_size=3).map(". ".join)


def _option(data):
    """A real menu and one of its options."""
    menu = data.draw(st.sampled_from(real_menus()), label="menu")
    return list(menu), data.draw(st.sampled_from(menu), label="option")


def _assert_reads(menu, answer, o):
    r = P.parse(menu, answer)
    if o.open_message:
        assert (r.status, r.option) == (P.ParseStatus.EMPTY_MESSAGE, o), (answer, r)
    else:
        assert r.ok and r.option == o and r.command == o.command, (answer, o.line(), r)


FAST = settings(max_examples=150, deadline=None)


@FAST
@given(st.data())
def test_ordinary_sentences_name_no_option(data):
    menu, _ = _option(data)
    answer = data.draw(prose) + data.draw(st.sampled_from(["", ".", "!", "?"]))
    r = P.parse(menu, answer)
    assert r.status is NO, (answer, r)


@FAST
@given(st.data())
def test_a_letter_ending_a_sentence_is_that_option(data):
    menu, o = _option(data)
    lead = data.draw(prose)
    letter = data.draw(st.sampled_from([o.letter, f"({o.letter})", f"**{o.letter}**", f'"{o.letter}"']))
    end = data.draw(st.sampled_from(["", ".", "!", "?", ". " + data.draw(prose) + "."]))
    sep = data.draw(st.sampled_from([" ", ", ", ": ", " - "]))
    _assert_reads(menu, f"{lead}{sep}{letter}{end}", o)


@FAST
@given(st.data())
def test_a_word_naming_an_option_then_its_letter(data):
    menu, o = _option(data)
    lead = data.draw(st.one_of(st.just(""), prose.map(lambda p: p + ". ")))
    word = data.draw(st.sampled_from(["Option", "option", "OPTION", "The best option is", "action", "My answer is",
                                      "Answer:", "My choice is", "I choose", "I pick", "I select", "letter"]))
    letter = data.draw(st.sampled_from([o.letter, o.letter.lower()])) if len(o.letter) == 1 else o.letter
    rest = "" if letter.islower() else data.draw(st.sampled_from(
        ["", ".", " is best.", " because " + data.draw(sentence), ", " + data.draw(sentence)]))
    _assert_reads(menu, f"{lead}{word} {letter}{rest}", o)


@FAST
@given(st.data())
def test_an_option_text_after_a_prefix(data):
    menu, o = _option(data)
    if o.open_message:
        return
    lead = data.draw(st.one_of(st.just(""), prose.map(lambda p: p + ". ")))
    prefix = data.draw(st.sampled_from(["Answer:", "My choice:", "Action:", "Final answer:", "I choose:",
                                        "Choice -", "**Answer**:", "The answer is", "So I will"]))
    text = data.draw(st.sampled_from([o.text, o.text.upper(), o.text.replace(" ", "  "), f"**{o.text}**"]))
    end = data.draw(st.sampled_from(["", ".", "!"]))
    _assert_reads(menu, f"{lead}{prefix} {text}{end}", o)


@FAST
@given(st.data())
def test_an_option_text_inside_a_sentence(data):
    menu, o = _option(data)
    if o.open_message:
        return
    before = data.draw(sentence)
    after = data.draw(st.one_of(st.just(""), st.lists(st.sampled_from(_WORDS), max_size=4).map(" ".join),
                                prose.map(lambda p: ". " + p)))
    _assert_reads(menu, f"{before} {o.text} {after}".strip() + ".", o)


@FAST
@given(st.data())
def test_a_label_then_the_text(data):
    menu, o = _option(data)
    if o.open_message:
        return
    label = data.draw(st.sampled_from(["{}.", "{})", "({})", "{}:", "{} -", "Option {}:", "[{}]"])).format(o.letter)
    tail = data.draw(st.sampled_from(["", ".", " " + "because " + data.draw(sentence)]))
    _assert_reads(menu, f"{label} {o.text}{tail}", o)


def test_a_mention_picks_the_option_naming_it():
    n = 0
    for menu in real_menus():
        for o in menu:
            if o.command.skill in (T.Skill.GRASP_TARGET, T.Skill.GRASP_CONTAINER):
                if sum(o.mentions[0] in p.mentions for p in menu) == 1:
                    _assert_reads(list(menu), f"I think I should pick up {o.mentions[0]} now. A quick win.", o)
                    n += 1
    assert n > 20


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_answers_naming_two_options_never_pick_another(data):
    """An answer naming the meant option and another one is read as the meant one or as a failure; the
    other one never comes out `ok`."""
    menu, o = _option(data)
    others = [p for p in menu if p != o]
    p = data.draw(st.sampled_from(others))

    def name(x):
        forms = [x.letter, f"option {x.letter}", f"({x.letter})", f"{x.letter}."]
        return data.draw(st.sampled_from(forms + ([] if x.open_message else [x.text])))

    joint = data.draw(st.sampled_from(["{o}, not {p}", "{o} or {p}", "{o} and {p}", "not {p} but {o}", "{o}. {p}",
                                       "{o} rather than {p}", "{lead} {o}, {lead} {p}"]))
    answer = joint.format(o=name(o), p=name(p), lead=data.draw(sentence))
    r = P.parse(menu, answer)
    assert not r.ok or r.option == o, (answer, r)


@settings(max_examples=300, deadline=None)
@given(st.data(), st.text(max_size=80))
def test_a_letter_amid_noise_is_that_option_or_a_failure(data, noise):
    """Any text without (NFKC-)ASCII letters around a letter: the letter's option or a named failure."""
    menu, o = _option(data)
    noise = "".join(ch for ch in noise
                    if not any(c.isascii() and c.isalpha() for c in unicodedata.normalize("NFKC", ch)))
    answer = data.draw(st.sampled_from(["{n} {x} {n}", "{n}{x}", "option {x} {n}"])).format(n=noise, x=o.letter)
    r = P.parse(menu, answer)
    assert not r.ok or r.option == o, (answer, r)


def _toy_menu():
    texts = ["go to <Diningroom> (1000)", "go to <Bedroom> (3000)", "go to <Livingroom> (4000)",
             "go to <Hallway> (5000)", "go to <Office> (1000)", "explore current room <Office> (2000)",
             "go grasp target object <pen> (967)", "transport objects I'm holding to the bed"]
    menu = [M.Option(letter, t, M.Command(T.Skill.GO_TO, i), (t[t.index("<"):],) if "<" in t else ())
            for i, (letter, t) in enumerate(zip(M.letters(len(texts)), texts))]
    return menu + [M.Option("I", "send a message: <your message>", M.Command(T.Skill.SEND_MESSAGE), (), True)]


@pytest.mark.parametrize("answer,status,letter,how", [
    ("I think B", OK, "B", "letter"),  # read as I before
    ("I will explore the room", NO, None, ""),  # read as I before
    ("A good choice is C", OK, "C", "letter"),  # read as A before
    ("The best action is B.", OK, "B", "letter"),  # no_option before
    ("Answer: go to <Office> (1000)", OK, "E", "text"),  # no_option before ("go" read as a letter)
    ("answer: go to the office", NO, None, ""),
    ("Is it B?", OK, "B", "letter"),
    ("option A is best", OK, "A", "letter"),
    ("A is best, not B", SEVERAL, None, "letter"),
    ("A or B", SEVERAL, None, "letter"),
    ("Answer: A good plan", NO, None, ""),
    ("The option I chose is B", OK, "B", "letter"),
    ("Action: I will go to <Office> (1000)", OK, "E", "text"),
    ("B) go to <Bedroom> (3000)", OK, "B", "text"),
    ("B. go to <Hallway> (5000)", SEVERAL, None, "text"),  # the letter and the text disagree
    ("Z", NO, None, "letter"),
    ("I think Z", NO, None, "letter"),
    ("b", OK, "B", "letter"),
    ("option c.", OK, "C", "letter"),
    ("I'm sure: G", OK, "G", "letter"),
    ("GO TO <OFFICE> (1000)", OK, "E", "exact"),
    ("I think I should pick up <pen> (967) now.", OK, "G", "mention"),
    ("**B**\n\nI chose B because A is farther.", OK, "B", "letter"),  # the first line is the answer
    ("OK\nB", OK, "B", "letter"),
    ("explore current room <Office> (2000), then go to <Office> (1000)", SEVERAL, None, "text"),
])
def test_examples(answer, status, letter, how):
    r = P.parse(_toy_menu(), answer)
    assert (r.status, r.option.letter if r.option else None, r.how) == (status, letter, how)


def test_answers_that_parsed_before_parse_the_same():
    menu = _toy_menu()
    for o in menu[:-1]:
        for answer in (o.letter, f"{o.letter}.", f"({o.letter})", o.text, o.line(), f"  {o.text.upper()}.  "):
            r = P.parse(menu, answer)
            assert (r.status, r.option, r.command) == (OK, o, o.command), answer
    assert P.parse(menu, "I").status is P.ParseStatus.EMPTY_MESSAGE
    for answer in ("I. send a message: hi Bob", "send a message: hi Bob", "I think I should send a message: hi Bob"):
        r = P.parse(menu, answer)
        assert r.ok and r.how == "message" and r.command.text == "hi Bob", answer


@pytest.mark.parametrize("answer", [None, b"B", 2, ["B"], object()])
def test_non_strings_are_a_named_failure(answer):
    r = P.parse(_toy_menu(), answer)
    assert (r.status, r.option, r.command, r.ok) == (P.ParseStatus.NOT_TEXT, None, None, False)


def test_the_length_cut_applies_after_normalisation():
    assert len(P.clean("\ufdfa" * P.MAX_ANSWER_CHARS)) == P.MAX_ANSWER_CHARS  # each one is 18 characters in NFKC
    assert len(P.clean("\ufdfa")) == 18
    assert len(P.clean("x" * 10**6)) == P.MAX_ANSWER_CHARS


_PATHOLOGICAL = ["\n", "B ", "b ", "I ", "A good ", "option ", "<", "<a> (1) ", "go to <Bedroom> (3000) ",
                 "go to <Bedroom> (3000)", "A or ", "(", "x", "option b ", " ", "send a message", ". ", "e\u0301",
                 "\u0301\u0316", "\ufdfa"]


def test_long_answers_parse_in_bounded_time():
    """200,000 characters of each shape parse in well under a second (they are cut to MAX_ANSWER_CHARS)."""
    menu = _toy_menu()
    start = time.perf_counter()
    for shape in _PATHOLOGICAL:
        assert isinstance(P.parse(menu, (shape * 200_000)[:200_000]).status, P.ParseStatus)
    assert time.perf_counter() - start < 2.0  # about 0.05 s


def test_the_rules_are_linear_in_the_answer_length(monkeypatch):
    """With the cut lifted, 200,000 characters of each shape (runs of newlines, letters, words naming
    options, mentions, option texts, brackets) parse in about 2 s in all; a rule quadratic in the length
    would take minutes. Runs of combining marks are left out: CPython's normalisation sorts them in
    quadratic time, which the cut bounds (under 0.05 s for MAX_ANSWER_CHARS of them)."""
    menu = _toy_menu()
    monkeypatch.setattr(P, "MAX_ANSWER_CHARS", 200_000)
    start = time.perf_counter()
    for shape in _PATHOLOGICAL[:-2]:
        P.parse(menu, (shape * 200_000)[:200_000])
    assert time.perf_counter() - start < 30.0
